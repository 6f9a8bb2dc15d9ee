"""The compiled core against an independent numpy implementation of paper eq. 8/11, the basis,
the modulation and the projection; and every bad-input error."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import slipmpc
from slipmpc import (
    DTypeError,
    GaussianBasis,
    InputError,
    NonFiniteError,
    ParameterError,
    ShapeError,
    SlipMpcError,
)

# --- independent reference implementation (plain numpy, the paper's formulas) ---------------


def np_to_spherical(x: np.ndarray) -> np.ndarray:
    out = np.zeros_like(x, dtype=np.float64)
    for base in (0, 3):
        v = x[..., base : base + 3].astype(np.float64)
        # Divided by the largest component first: squares of tiny components underflow, and
        # subnormal ones (|v| < 2.2e-308) carry too few digits for z/ρ to give the direction
        # (hypothesis found (5e-324, 5e-324, 5e-324), whose φ came out 60° instead of 54.7°).
        scale = np.max(np.abs(v), axis=-1)
        u = v / np.where(scale > 0, scale, 1.0)[..., None]
        norm = np.sqrt(np.sum(u**2, axis=-1))
        rho = scale * norm
        safe = np.where(norm > 0, norm, 1.0)
        out[..., base] = rho
        out[..., base + 1] = np.where(rho > 0, np.arctan2(v[..., 1], v[..., 0]), 0.0)
        out[..., base + 2] = np.where(rho > 0, np.arccos(np.clip(u[..., 2] / safe, -1, 1)), 0.0)
    return out


def np_to_twist(s: np.ndarray) -> np.ndarray:
    out = np.zeros_like(s, dtype=np.float64)
    for base in (0, 3):
        rho, theta, phi = (s[..., base + i] for i in range(3))
        out[..., base] = rho * np.sin(phi) * np.cos(theta)
        out[..., base + 1] = rho * np.sin(phi) * np.sin(theta)
        out[..., base + 2] = rho * np.cos(phi)
    return out


def np_basis(n: int, c: int, h: float) -> np.ndarray:
    t = np.linspace(0.0, 1.0, c) if c > 1 else np.zeros(1)
    centres = np.linspace(0.0, 1.0, n) if n > 1 else np.array([0.5])
    phi = np.exp(-((t[None, :] - centres[:, None]) ** 2) / (2 * h))
    return phi / phi.sum(axis=0, keepdims=True)


def np_modulate(reference: np.ndarray, weights: np.ndarray, basis: np.ndarray) -> np.ndarray:
    zeta = np.einsum("...kj,kt->...tj", weights, basis)  # [..., c, 6]
    return np_to_twist(np_to_spherical(reference) + zeta)


def np_project(traj: np.ndarray, observed: np.ndarray, lb, ub) -> np.ndarray:
    out = traj.astype(np.float64).copy()
    prev = np.broadcast_to(observed, (*out.shape[:-2], 6)).astype(np.float64).copy()
    for i in range(out.shape[-2]):
        out[..., i, :] = prev + np.clip(out[..., i, :] - prev, lb, ub)
        prev = out[..., i, :]
    return out


finite = st.floats(-5.0, 5.0, allow_nan=False, allow_infinity=False)


def twists(shape) -> st.SearchStrategy[np.ndarray]:
    return hnp.arrays(np.float64, shape, elements=finite)


# --- spherical maps ---------------------------------------------------------------------------


@given(twists(st.tuples(st.integers(0, 4), st.integers(1, 3), st.just(6))))
def test_spherical_matches_numpy_and_round_trips(x: np.ndarray) -> None:
    s = slipmpc.twist_to_spherical(x)
    assert s.shape == x.shape
    assert s.dtype == np.float64
    ref = np_to_spherical(x)
    # The azimuth of a vector with only a z part is convention-dependent; compare ρ and φ
    # everywhere and θ where the xy part is not negligible.
    for base in (0, 3):
        np.testing.assert_allclose(s[..., base], ref[..., base], atol=1e-12)
        np.testing.assert_allclose(s[..., base + 2], ref[..., base + 2], atol=1e-6)
        xy = np.linalg.norm(x[..., base : base + 2], axis=-1) > 1e-6
        np.testing.assert_allclose(s[..., base + 1][xy], ref[..., base + 1][xy], atol=1e-12)
    np.testing.assert_allclose(slipmpc.spherical_to_twist(s), x, atol=1e-12)
    np.testing.assert_allclose(np_to_twist(s), x, atol=1e-12)


def test_known_values_and_zero_convention() -> None:
    s = slipmpc.twist_to_spherical(np.array([0.0, 2.0, 0.0, 0.0, 0.0, -3.0]))
    np.testing.assert_allclose(s, [2.0, np.pi / 2, np.pi / 2, 3.0, 0.0, np.pi], atol=1e-15)
    zero = slipmpc.twist_to_spherical(np.zeros((2, 6)))
    np.testing.assert_array_equal(zero, np.zeros((2, 6)))
    assert np.all(slipmpc.spherical_to_twist(np.array([0.0, 1.0, 2.0, 0.0, -1.0, 3.0])) == 0)


def test_precision_follows_dtype() -> None:
    x32 = np.random.default_rng(0).normal(size=(5, 6)).astype(np.float32)
    s32 = slipmpc.twist_to_spherical(x32)
    assert s32.dtype == np.float32
    np.testing.assert_allclose(s32, np_to_spherical(x32.astype(np.float64)), atol=1e-5)
    # Lists are read as float64.
    assert slipmpc.twist_to_spherical([[1.0, 0, 0, 0, 0, 1]]).dtype == np.float64
    # Non-contiguous views are read in logical order.
    big = np.random.default_rng(1).normal(size=(6, 12))
    view = big[:, ::2]
    np.testing.assert_allclose(
        slipmpc.twist_to_spherical(view), slipmpc.twist_to_spherical(view.copy())
    )


def test_integer_and_byte_swapped_arrays_are_read_as_their_values() -> None:
    # As lists of the same values are: integers as float64, the other byte order as this one.
    x = np.arange(12).reshape(2, 6)
    want = slipmpc.twist_to_spherical(x.tolist())
    for a in (x, x.astype(np.uint8), x.astype(np.float64).astype(">f8")):
        got = slipmpc.twist_to_spherical(a)
        assert got.dtype == np.float64
        np.testing.assert_array_equal(got, want)
    swapped32 = slipmpc.twist_to_spherical(x.astype(">f4"))
    assert swapped32.dtype == np.float32
    np.testing.assert_array_equal(swapped32, slipmpc.twist_to_spherical(x.astype(np.float32)))


def test_memory_layout_does_not_change_results() -> None:
    # Fortran-ordered arrays (a transpose of a C array is one) were read in memory order.
    rng = np.random.default_rng(2)
    x = rng.normal(size=(10, 6))
    weights = rng.normal(scale=0.1, size=(3, 6))
    layouts = {
        "fortran": np.asfortranarray,
        "transpose of a transpose": lambda a: a.T.copy().T,
        "strided": lambda a: np.repeat(a, 2, axis=-1)[..., ::2],
    }
    calls = {
        "twist_to_spherical": lambda a, w: slipmpc.twist_to_spherical(a),
        "spherical_to_twist": lambda a, w: slipmpc.spherical_to_twist(a),
        "modulate": lambda a, w: slipmpc.modulate(a, w, B),
        "project_acceleration": lambda a, w: slipmpc.project_acceleration(
            a, np.zeros(6), -0.05, 0.05
        ),
    }
    for name, call in calls.items():
        want = call(x, weights)
        for layout, convert in layouts.items():
            got = call(convert(x), convert(weights))
            np.testing.assert_array_equal(got, want, err_msg=f"{name}, {layout}")
            assert got.flags.c_contiguous


def test_float64_values_beyond_float32_are_an_error_not_inf() -> None:
    r32 = np.zeros((10, 6), np.float32)
    with pytest.raises(ParameterError, match=r"weights: values must lie within float32's range"):
        slipmpc.modulate(r32, [[1e39] * 6] * 3, B)
    with pytest.raises(ParameterError, match=r"observed: .*float32's range.*1e39 at flat index 2"):
        slipmpc.project_acceleration(r32, [0, 0, 1e39, 0, 0, 0], -0.05, 0.05)
    # In float64 the same values are fine.
    assert np.isfinite(slipmpc.modulate(R, [[1e39] * 6] * 3, B)).all()


@pytest.mark.parametrize(
    ("value", "got"),
    [
        ([["0.1"] * 6], "a list that does not hold only numbers"),
        ([[True] * 6], "a list that does not hold only numbers"),
        ([None] * 6, "a list that does not hold only numbers"),
        (True, r"got a bool$"),
    ],
)
def test_sequences_must_hold_numbers(value: object, got: str) -> None:
    # numpy alone would parse the strings and take the booleans as 0 and 1.
    with pytest.raises(DTypeError, match=got):
        slipmpc.twist_to_spherical(value)
    assert slipmpc.twist_to_spherical([[1, 0, 0, 0, 0, 1]]).dtype == np.float64  # ints are


# --- basis ------------------------------------------------------------------------------------


@given(st.integers(1, 6), st.integers(1, 25), st.floats(1e-3, 2.0))
def test_basis_matches_numpy(n: int, c: int, h: float) -> None:
    b = GaussianBasis(n, c, h)
    assert (b.n_basis, b.horizon, b.width) == (n, c, h)
    assert b.matrix.shape == (n, c)
    np.testing.assert_allclose(b.matrix, np_basis(n, c, h), atol=1e-12)
    np.testing.assert_allclose(b.matrix.sum(axis=0), 1.0, atol=1e-12)


def test_basis_is_finite_for_any_positive_width() -> None:
    # A subnormal width gave NaN columns, and modulate with zero weights NaN plans.
    b = GaussianBasis(3, 10, 5e-324)
    assert np.isfinite(b.matrix).all()
    np.testing.assert_allclose(b.matrix.sum(axis=0), 1.0)
    np.testing.assert_array_equal(slipmpc.modulate(R + 0.1, W, b), R + 0.1)


def test_basis_defaults_repr_pickle() -> None:
    b = GaussianBasis()
    assert (b.n_basis, b.horizon, b.width) == (3, 10, 0.015)
    assert repr(b) == "GaussianBasis(n_basis=3, horizon=10, width=0.015)"
    assert pickle.loads(pickle.dumps(b)) == b
    assert b != GaussianBasis(4)
    assert hash(b) == hash(GaussianBasis(3, 10, 0.015))


@pytest.mark.parametrize(
    ("args", "name"),
    [
        ((0, 10, 0.01), "n_basis"),
        ((-2, 10, 0.01), "n_basis"),
        ((3, 0, 0.01), "horizon"),
        ((3, 10, 0.0), "width"),
        ((3, 10, -1.0), "width"),
        ((3, 10, float("nan")), "width"),
        # Sizes that aborted the process on allocation.
        ((2**24, 2**24, 0.01), r"n_basis: must be an integer in \[1, 1024\]"),
        ((3, 2**40, 0.01), r"horizon: must be an integer in \[1, 4096\]"),
    ],
)
def test_basis_rejects_bad_parameters(args: tuple[int, int, float], name: str) -> None:
    with pytest.raises(ParameterError, match=name):
        GaussianBasis(*args)


# --- modulation -------------------------------------------------------------------------------


@settings(max_examples=50)
@given(twists((10, 6)), hnp.arrays(np.float64, (3, 6), elements=st.floats(-0.5, 0.5)))
@example(np.full((10, 6), 5e-324), np.full((3, 6), 0.5))  # subnormal reference twists
def test_modulate_matches_numpy(reference: np.ndarray, weights: np.ndarray) -> None:
    b = GaussianBasis()
    out = slipmpc.modulate(reference, weights, b)
    assert out.shape == (10, 6)
    expected = np_modulate(reference, weights, b.matrix)
    # arccos(z/ρ) (eq. 8, as the numpy reference computes it) loses half the digits near the
    # poles, where the core uses the equivalent atan2 form: compare tightly away from them.
    np.testing.assert_allclose(out, expected, atol=1e-7)
    s = np_to_spherical(reference)
    away = np.all(np.abs(np.cos(s[:, [2, 5]])) < 0.999, axis=1)
    np.testing.assert_allclose(out[away], expected[away], atol=1e-10)


@given(twists((10, 6)), st.integers(0, 5))
def test_zero_weights_return_reference_exactly(reference: np.ndarray, n: int) -> None:
    out = slipmpc.modulate(reference, np.zeros((n, 3, 6)), GaussianBasis())
    assert out.shape == (n, 10, 6)
    for candidate in out:
        np.testing.assert_array_equal(candidate, reference)


def test_batched_modulation_f32_and_f64() -> None:
    rng = np.random.default_rng(2)
    b = GaussianBasis(4, 12, 0.02)
    reference = rng.normal(size=(12, 6))
    weights = rng.normal(scale=0.3, size=(300, 4, 6))
    out = slipmpc.modulate(reference, weights, b)
    assert out.shape == (300, 12, 6)
    np.testing.assert_allclose(out, np_modulate(reference, weights, b.matrix), atol=1e-10)
    out32 = slipmpc.modulate(reference.astype(np.float32), weights.astype(np.float32), b)
    assert out32.dtype == np.float32
    np.testing.assert_allclose(out32, out, atol=2e-5)
    # Mixed precisions compute in float64.
    assert slipmpc.modulate(reference.astype(np.float32), weights, b).dtype == np.float64


# --- projection -------------------------------------------------------------------------------


@given(
    hnp.arrays(
        np.float64, st.tuples(st.integers(1, 3), st.integers(1, 12), st.just(6)), elements=finite
    ),
    twists((6,)),
    hnp.arrays(np.float64, (6,), elements=st.floats(0.001, 1.0)),
    hnp.arrays(np.float64, (6,), elements=st.floats(0.001, 1.0)),
)
def test_projection_matches_numpy_holds_bounds_and_is_idempotent(traj, observed, lo, hi) -> None:
    lb, ub = -lo, hi
    out = slipmpc.project_acceleration(traj, observed, lb, ub)
    assert out.shape == traj.shape
    np.testing.assert_allclose(out, np_project(traj, observed, lb, ub), atol=1e-12)
    steps = np.diff(
        np.concatenate([np.broadcast_to(observed, (traj.shape[0], 1, 6)), out], 1), axis=1
    )
    assert np.all(steps >= lb - 1e-12)
    assert np.all(steps <= ub + 1e-12)
    np.testing.assert_array_equal(slipmpc.project_acceleration(out, observed, lb, ub), out)
    single = slipmpc.project_acceleration(traj[0], observed, lb, ub)
    np.testing.assert_array_equal(single, out[0])


def test_projection_scalar_bounds_keep_float32() -> None:
    traj = np.ones((10, 6), dtype=np.float32)
    out = slipmpc.project_acceleration(traj, np.zeros(6, np.float32), -0.1, 0.1)
    assert out.dtype == np.float32
    np.testing.assert_allclose(out[:, 0], np.linspace(0.1, 1.0, 10), atol=1e-6)


# --- bad input --------------------------------------------------------------------------------


def test_error_hierarchy() -> None:
    for cls in (ShapeError, DTypeError, NonFiniteError, ParameterError):
        assert issubclass(cls, InputError)
    assert issubclass(InputError, SlipMpcError)
    assert issubclass(InputError, ValueError)
    assert ShapeError.__module__ == "slipmpc"


B = GaussianBasis()
R = np.zeros((10, 6))
W = np.zeros((3, 6))


@pytest.mark.parametrize(
    ("call", "error", "message"),
    [
        (
            lambda: slipmpc.twist_to_spherical(np.zeros((3, 5))),
            ShapeError,
            r"x: expected shape \[\.\.\., 6\], got \[3, 5\]",
        ),
        (lambda: slipmpc.twist_to_spherical(np.zeros(())), ShapeError, r"got \[\]"),
        (lambda: slipmpc.spherical_to_twist(np.zeros((2, 7))), ShapeError, r"s: expected"),
        (
            lambda: slipmpc.twist_to_spherical(np.zeros((2, 6), dtype=bool)),
            DTypeError,
            r"x: expected numbers \(a float32, float64 or integer array, .*\), got bool$",
        ),
        (
            lambda: slipmpc.twist_to_spherical(np.zeros((2, 6), dtype=np.complex128)),
            DTypeError,
            "float32, float64 or integer array",
        ),
        (lambda: slipmpc.twist_to_spherical("abc"), DTypeError, "str"),
        (
            lambda: slipmpc.twist_to_spherical(np.array([0, 0, np.nan, 0, 0, 0])),
            NonFiniteError,
            r"x: all values must be finite, found NaN at flat index 2",
        ),
        (
            lambda: slipmpc.spherical_to_twist(np.array([0, 0, 0, np.inf, 0, 0])),
            NonFiniteError,
            "inf at flat index 3",
        ),
        (
            lambda: slipmpc.modulate(np.zeros((9, 6)), W, B),
            ShapeError,
            r"reference: expected shape \[10, 6\].*got \[9, 6\]",
        ),
        (
            lambda: slipmpc.modulate(R, np.zeros((4, 6)), B),
            ShapeError,
            r"weights: expected shape \[3, 6\] or \[N, 3, 6\].*got \[4, 6\]",
        ),
        (lambda: slipmpc.modulate(R, np.zeros((2, 2, 3, 6)), B), ShapeError, "weights"),
        (lambda: slipmpc.modulate(R, np.full((3, 6), np.nan), B), NonFiniteError, "weights"),
        (lambda: slipmpc.modulate(R, W.astype(np.float16), B), DTypeError, "weights"),
        (lambda: slipmpc.modulate(R, W, "basis"), TypeError, "GaussianBasis"),
        (
            lambda: slipmpc.project_acceleration(np.zeros(6), np.zeros(6), -1, 1),
            ShapeError,
            r"trajectory: expected shape \[horizon, 6\] or \[N, horizon, 6\]",
        ),
        (
            lambda: slipmpc.project_acceleration(R, np.zeros(5), -1, 1),
            ShapeError,
            r"observed: expected shape \[6\], got \[5\]",
        ),
        (
            lambda: slipmpc.project_acceleration(R, np.zeros(6), np.zeros(5) - 1, 1),
            ShapeError,
            r"lb: expected shape a scalar or \[6\]",
        ),
        (
            lambda: slipmpc.project_acceleration(R, np.zeros(6), 0.0, 1.0),
            ParameterError,
            r"lb: every component must be < 0",
        ),
        (
            lambda: slipmpc.project_acceleration(R, np.zeros(6), -1.0, -0.5),
            ParameterError,
            r"ub: every component must be > 0",
        ),
        (
            lambda: slipmpc.project_acceleration(R, np.full(6, np.nan), -1, 1),
            NonFiniteError,
            "observed",
        ),
        (lambda: slipmpc.project_acceleration(R, np.zeros(6), -1, np.nan), NonFiniteError, "ub"),
    ],
)
def test_bad_input_raises_clear_errors(call, error: type[Exception], message: str) -> None:
    with pytest.raises(error, match=message):
        call()
