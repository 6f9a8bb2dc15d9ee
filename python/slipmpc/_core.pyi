"""Type stubs for the compiled core ``slipmpc._core`` (Rust, pyo3)."""

from typing import Any, TypeAlias, TypedDict, Unpack, final

import numpy as np
import numpy.typing as npt

_FloatArray: TypeAlias = npt.NDArray[np.float32] | npt.NDArray[np.float64]
# ndarrays of float32/float64 keep their precision; integer ndarrays are read as float64;
# scalars and nested sequences are read as float64 and follow a float32 ndarray's precision
# when mixed with one.
_ArrayLike: TypeAlias = _FloatArray | float | Any

__all__ = [
    "CONTEXT",
    "DEFAULT_SLIP_THRESHOLD",
    "HORIZON",
    "HORIZON_KEY",
    "KIND_KEY",
    "MAX_ANGULAR_TWIST",
    "MAX_LINEAR_TWIST",
    "MAX_TACTILE",
    "PRECISION_KEY",
    "STAMP_KEY",
    "STATE_NAMES",
    "TACTILE_DIM",
    "TWIST_DIM",
    "ConcurrentUseError",
    "ControllerCore",
    "DTypeError",
    "GaussianBasis",
    "InputError",
    "ModelFileError",
    "NonFiniteError",
    "OnnxRuntimeError",
    "OptimiserConfig",
    "ParameterError",
    "ShapeError",
    "SlipMpcError",
    "StepResult",
    "__version__",
    "modulate",
    "project_acceleration",
    "read_model_file",
    "spherical_to_twist",
    "stamped_model",
    "twist_to_spherical",
]

__version__: str
CONTEXT: int
"""Frames (control steps) of context the forward model reads (10)."""
HORIZON: int
"""Steps the forward model predicts, and the default optimisation horizon (10)."""
TACTILE_DIM: int
"""Values in one tactile frame: 16 taxels × (shear x, shear y, normal z) (48)."""
TWIST_DIM: int
"""Components of a twist (6)."""
STATE_NAMES: tuple[str, ...]
"""The six state tensors ``actp_encode`` returns and the rollout graphs take, in order."""
DEFAULT_SLIP_THRESHOLD: float
"""Slip threshold of models that carry no calibrated one (0.5)."""
MAX_LINEAR_TWIST: float
"""Largest |V_x|, |V_y|, |V_z| the controllers accept, m/s: 17, 10x the Panda's Cartesian speed
limit (1.7 m/s), so noise and bad-but-real values pass and garbage (1e38) is a ParameterError."""
MAX_ANGULAR_TWIST: float
"""Largest |W_x|, |W_y|, |W_z| the controllers accept, rad/s: 25, 10x the Panda's 2.5 rad/s."""
MAX_TACTILE: float
"""Largest |value| of a tactile frame the controllers accept, N: 1000 (a uSkin taxel reads a
few N; 25x the gripper's whole 40 N on one taxel)."""
STAMP_KEY: str
"""Metadata key of a graph's weight stamp (``"slipmpc_sha256"``): the SHA-256 of the file as
serialised without that entry."""
KIND_KEY: str
"""Metadata key of a graph's kind (``"slipmpc_kind"``)."""
PRECISION_KEY: str
"""Metadata key of a graph's weight precision (``"precision"``: ``"fp32"`` or ``"int8"``)."""
HORIZON_KEY: str
"""Metadata key of the horizon a forward model was exported for (``"horizon"``)."""

class SlipMpcError(Exception):
    """Base class of every error slipmpc raises."""

class InputError(SlipMpcError, ValueError):
    """An argument was wrong: its shape, dtype, values or a parameter's range."""

class ShapeError(InputError):
    """An array had the wrong shape."""

class DTypeError(InputError):
    """An array held something other than numbers (float32, float64 or integers)."""

class NonFiniteError(InputError):
    """An input held NaN or infinity."""

class ParameterError(InputError):
    """A parameter was outside its allowed range."""

@final
class ModelFileError(InputError):
    """A model file is missing, malformed or does not honour the I/O contract."""

class OnnxRuntimeError(SlipMpcError, RuntimeError):
    """ONNX Runtime could not be loaded (missing or too old library) or failed to run."""

class ConcurrentUseError(SlipMpcError, RuntimeError):
    """A controller was called from a second thread while a first was in it: a controller is
    not shared between threads, each thread needs its own."""

@final
class GaussianBasis:
    """Column-normalised Gaussian basis Φ [n_basis, horizon] on normalised time [0, 1].

    Φ_k(t) = exp(−(t − c_k)² / (2·width)), centres c_k evenly spaced on [0, 1]; each column
    (time step) sums to 1.
    """

    def __new__(cls, n_basis: int = 3, horizon: int = 10, width: float = 0.015) -> GaussianBasis:
        """n_basis in [1, 1024] and horizon in [1, 4096] (integers, not bools), width a finite
        number > 0; anything else is a ParameterError naming the range."""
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

    θ = atan2(y, x) ∈ [−π, π] (−π only where y is −0.0, as IEEE's atan2 gives), φ =
    arccos(z/ρ) ∈ [0, π]; a zero vector maps to (0, 0, 0).
    The output is finite: a row whose norm overflows the precision (float32 components near
    3.4e38) is a ParameterError naming the row.
    """

def spherical_to_twist(s: _ArrayLike) -> _FloatArray:
    """Spherical [..., 6] (ρ_v, θ_v, φ_v, ρ_w, θ_w, φ_w) → twists [..., 6] (finite, as above)."""

def modulate(reference: _ArrayLike, weights: _ArrayLike, basis: GaussianBasis) -> _FloatArray:
    """Executed twists: reference [horizon, 6] + weights [n_basis, 6] → [horizon, 6], or
    weights [N, n_basis, 6] → [N, horizon, 6]. Residuals ζ = wᵀΦ are added in spherical
    coordinates; zero weights return the reference exactly. The output is finite: a reference
    row or a candidate whose plan overflows the precision is a ParameterError naming it."""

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
    def accepted(self) -> bool:
        """True when a bent plan replaced the reference: the optimiser ran and found a plan,
        other than the projected reference, predicted safer than the reference by
        ``min_risk_reduction``; otherwise the plan is the projected reference."""
    @property
    def elapsed_ms(self) -> float: ...
    @property
    def inference_ms(self) -> float:
        """Of ``elapsed_ms``, the time spent in ONNX Runtime."""

class _Settings(TypedDict, total=False):
    """The keyword arguments of :class:`OptimiserConfig` (each a property of it)."""

    samples: int
    iterations: int
    elites: int
    shrink: float
    keep_elites: float
    noise_colour: float
    initial_std: float | _ArrayLike
    min_std_fraction: float
    momentum: float
    threshold: float | None
    lower: float | _ArrayLike
    upper: float | _ArrayLike
    warm_start: bool
    seed: int
    uncertainty: float
    min_risk_reduction: float
    gentle_bends: bool
    hasten: bool
    n_basis: int
    horizon: int
    width: float

@final
class OptimiserConfig:
    """Settings of the trajectory controllers' optimiser and Gaussian basis (immutable).

    ``OptimiserConfig(**settings)`` starts from the defaults; :meth:`replace` returns a copy with
    some settings changed. Unknown names and out-of-range values raise :class:`ParameterError`.
    """

    keys: tuple[str, ...]
    """The names of the settings."""
    def __new__(cls, **settings: Unpack[_Settings]) -> OptimiserConfig: ...
    def replace(self, **changes: Unpack[_Settings]) -> OptimiserConfig:
        """A copy with the given settings changed."""
    def to_dict(self) -> dict[str, Any]:
        """The settings as a plain dict (the keyword arguments that rebuild this config)."""
    @property
    def samples(self) -> int:
        """Candidates of the first iteration (default 40)."""
    @property
    def iterations(self) -> int:
        """Iterations per control step (default 3)."""
    @property
    def elites(self) -> int:
        """Elites that set the next sampling distribution (default 5)."""
    @property
    def shrink(self) -> float:
        """The population is divided by this each iteration (≥ 1)."""
    @property
    def keep_elites(self) -> float:
        """Fraction of the elites carried into the next iteration."""
    @property
    def noise_colour(self) -> float:
        """Noise colour β across the basis functions (0 white, 2 Brownian)."""
    @property
    def initial_std(self) -> list[float]:
        """Initial spread of each weight column [ρ_v (m/s), θ_v, φ_v (rad), ρ_w (rad/s), θ_w,
        φ_w (rad)]."""
    @property
    def min_std_fraction(self) -> float:
        """Lower bound on the spread, as a fraction of ``initial_std``."""
    @property
    def momentum(self) -> float:
        """Weight of the previous distribution in the update (iCEM's α)."""
    @property
    def threshold(self) -> float | None:
        """A step is predicted to slip when its probability is ≥ this; None: the models'
        calibrated threshold."""
    @property
    def lower(self) -> list[float]:
        """Per-step twist change bounds lb < 0 (m/s, rad/s per control step)."""
    @property
    def upper(self) -> list[float]:
        """Per-step twist change bounds ub > 0 (m/s, rad/s per control step)."""
    @property
    def warm_start(self) -> bool:
        """Start each search from the previous step's solution shifted by one step."""
    @property
    def seed(self) -> int:
        """Seed of the sampler."""
    @property
    def uncertainty(self) -> float:
        """κ of an ensemble's upper bound on slip, mean + κ·std of its members (default 1)."""
    @property
    def min_risk_reduction(self) -> float:
        """How much lower a bent plan's largest predicted slip must be than the reference's for
        it to be executed instead of the reference (default 0.05)."""
    @property
    def gentle_bends(self) -> bool:
        """Cap every plan's twist change per step (its norm, linear and angular apart), the
        projected reference's included, at the reference's own largest change over the
        horizon and since the last step (+25 % for the arm's tracking error, at least a fifth
        of the bounds), so that neither a bend nor the return to the reference after one
        accelerates the hand, and loads the grasp, much harder than the plan would (default
        True)."""
    @property
    def hasten(self) -> bool:
        """Whether a bend may make the hand faster than the reference (default False: every
        candidate's linear speed is capped at the reference's, step by step, before the
        projection onto the bounds, so that bends change the plan's timing by slowing it only
        and do not carry the hand ahead of the plan, past where it stops)."""
    @property
    def n_basis(self) -> int:
        """Basis functions n (default 3)."""
    @property
    def horizon(self) -> int:
        """Horizon c in control steps (default 10)."""
    @property
    def width(self) -> float:
        """Variance h of each Gaussian on normalised time (default 0.015)."""
    def __getnewargs_ex__(self) -> tuple[tuple[()], dict[str, Any]]: ...
    def __eq__(self, other: object, /) -> bool: ...
    def __hash__(self) -> int: ...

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
        config: OptimiserConfig | None = None,
        fused: str | None = None,
        precision: str = "fp32",
    ) -> ControllerCore:
        """Every model file is checked before it is loaded (see :func:`read_model_file`, with
        the config's horizon); ``precision`` "int8" loads ``model_b`` as the int8 rollout."""
    def step(
        self,
        tactile_context: _ArrayLike,
        robot_context: _ArrayLike,
        reference: _ArrayLike,
        observed: _ArrayLike,
    ) -> StepResult:
        """One control step. Twists beyond ±MAX_LINEAR_TWIST / ±MAX_ANGULAR_TWIST and tactile
        values beyond ±MAX_TACTILE are a ParameterError; the result is finite or an error. Not
        shared between threads: a second thread entering while one is in ``step`` or
        ``reset`` gets a :class:`ConcurrentUseError` (each thread needs its own controller)."""
    def follow(
        self,
        tactile_context: _ArrayLike,
        robot_context: _ArrayLike,
        reference: _ArrayLike,
        observed: _ArrayLike,
    ) -> StepResult:
        """One control step that executes the reference projected onto the acceleration
        bounds, whatever slip is predicted for it; inputs and errors as for ``step``."""
    def reset(self) -> None:
        """Clears the warm start and re-seeds the sampler (ConcurrentUseError while another
        thread is in ``step`` or ``follow``)."""
    @property
    def mode(self) -> str: ...
    @property
    def config(self) -> OptimiserConfig: ...

def read_model_file(
    path: str, kind: str, horizon: int | None = None
) -> tuple[bytes, dict[str, str]]:
    """Read model file ``path`` and check it as a graph of ``kind`` (a key of
    ``slipmpc.model_files.GRAPH_IO``): its weight stamp matches its bytes, its kind and
    precision metadata are ``kind``'s, its ``horizon`` metadata is ``horizon`` (when given),
    every initializer is finite and no tensor lives in an external file. Returns the bytes
    (load these: they are what was checked) and the metadata (the stamp left out).
    ModelFileError names the file and what mismatched; ParameterError a bad kind or horizon."""

def stamped_model(data: bytes, source: str = "model") -> bytes:
    """``data`` (an ONNX model) with a fresh weight stamp as its last record; ModelFileError
    (naming ``source``) if it does not parse or holds non-finite weights or external data."""
