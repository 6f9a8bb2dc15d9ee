"""Type stubs for the compiled core ``slipmpc._core`` (Rust, pyo3)."""

from typing import Any, TypeAlias, final

import numpy as np
import numpy.typing as npt

_FloatArray: TypeAlias = npt.NDArray[np.float32] | npt.NDArray[np.float64]
# ndarrays of float32/float64 keep their precision; scalars and nested sequences are read as
# float64 and follow a float32 ndarray's precision when mixed with one.
_ArrayLike: TypeAlias = _FloatArray | float | Any

__all__ = [
    "ControllerCore",
    "DTypeError",
    "GaussianBasis",
    "InputError",
    "ModelFileError",
    "NonFiniteError",
    "OnnxRuntimeError",
    "ParameterError",
    "ShapeError",
    "SlipMpcError",
    "StepResult",
    "__version__",
    "modulate",
    "project_acceleration",
    "spherical_to_twist",
    "twist_to_spherical",
]

__version__: str

class SlipMpcError(Exception):
    """Base class of every error slipmpc raises."""

class InputError(SlipMpcError, ValueError):
    """An argument was wrong: its shape, dtype, values or a parameter's range."""

class ShapeError(InputError):
    """An array had the wrong shape."""

class DTypeError(InputError):
    """An array had an element type other than float32/float64."""

class NonFiniteError(InputError):
    """An input held NaN or infinity."""

class ParameterError(InputError):
    """A parameter was outside its allowed range."""

@final
class ModelFileError(InputError):
    """A model file is missing, malformed or does not honour the I/O contract."""

class OnnxRuntimeError(SlipMpcError, RuntimeError):
    """ONNX Runtime could not be loaded (missing or too old library) or failed to run."""

@final
class GaussianBasis:
    """Column-normalised Gaussian basis Φ [n_basis, horizon] on normalised time [0, 1].

    Φ_k(t) = exp(−(t − c_k)² / (2·width)), centres c_k evenly spaced on [0, 1]; each column
    (time step) sums to 1.
    """

    def __new__(
        cls, n_basis: int = 3, horizon: int = 10, width: float = 0.015
    ) -> GaussianBasis: ...
    @property
    def n_basis(self) -> int: ...
    @property
    def horizon(self) -> int:
        """Horizon c in control steps."""
    @property
    def width(self) -> float:
        """Variance h of each Gaussian on normalised time."""
    @property
    def matrix(self) -> npt.NDArray[np.float64]:
        """Φ as a new array [n_basis, horizon]."""
    def __getnewargs__(self) -> tuple[int, int, float]: ...
    def __eq__(self, other: object, /) -> bool: ...
    def __hash__(self) -> int: ...

def twist_to_spherical(x: _ArrayLike) -> _FloatArray:
    """Twists [..., 6] (m/s, rad/s) → spherical [..., 6] (ρ_v, θ_v, φ_v, ρ_w, θ_w, φ_w).

    θ = atan2(y, x) ∈ (−π, π], φ = arccos(z/ρ) ∈ [0, π]; a zero vector maps to (0, 0, 0).
    """

def spherical_to_twist(s: _ArrayLike) -> _FloatArray:
    """Spherical [..., 6] (ρ_v, θ_v, φ_v, ρ_w, θ_w, φ_w) → twists [..., 6]."""

def modulate(reference: _ArrayLike, weights: _ArrayLike, basis: GaussianBasis) -> _FloatArray:
    """Executed twists: reference [horizon, 6] + weights [n_basis, 6] → [horizon, 6], or
    weights [N, n_basis, 6] → [N, horizon, 6]. Residuals ζ = wᵀΦ are added in spherical
    coordinates; zero weights return the reference exactly."""

def project_acceleration(
    trajectory: _ArrayLike, observed: _ArrayLike, lb: _ArrayLike, ub: _ArrayLike
) -> _FloatArray:
    """Clamp each step's twist change into [lb, ub] (scalars or [6], lb < 0 < ub), the first
    step measured from the observed twist [6]. trajectory [horizon, 6] or [N, horizon, 6];
    returns the same shape. Idempotent."""

@final
class StepResult:
    """What one control step decided."""

    @property
    def command(self) -> npt.NDArray[np.float32]:
        """The twist to command now, [6] (m/s, rad/s)."""
    @property
    def plan(self) -> npt.NDArray[np.float32]:
        """The planned (executed) twists over the horizon, [horizon, 6]."""
    @property
    def slip_prob(self) -> npt.NDArray[np.float32]:
        """Predicted slip probability of the plan per horizon step, [horizon]."""
    @property
    def rov(self) -> float:
        """‖ζ‖² of the plan, the objective at the last iteration (0 on the fast path)."""
    @property
    def iterations(self) -> int: ...
    @property
    def evaluations(self) -> int: ...
    @property
    def feasible(self) -> bool: ...
    @property
    def optimised(self) -> bool:
        """False on the fast path: the reference, projected onto the acceleration bounds
        (clamped wherever its own steps, or its first step from the observed twist, change by
        more than a bound), was predicted slip-free and is the plan."""
    @property
    def elapsed_ms(self) -> float: ...
    @property
    def inference_ms(self) -> float:
        """Of ``elapsed_ms``, the time spent in ONNX Runtime."""

@final
class ControllerCore:
    """The compiled controller; use ``slipmpc.ProactiveController``."""

    def __new__(
        cls,
        runtime_library: str,
        mode: str,
        model_a: str,
        model_b: str,
        threads: int = 1,
        config: dict[str, Any] | None = None,
        fused: str | None = None,
    ) -> ControllerCore: ...
    def step(
        self,
        tactile_context: _ArrayLike,
        robot_context: _ArrayLike,
        reference: _ArrayLike,
        observed: _ArrayLike,
    ) -> StepResult: ...
    def reset(self) -> None: ...
    @property
    def mode(self) -> str: ...
    @property
    def config(self) -> dict[str, Any]: ...
