"""Draws from stated ranges: objects, task poses, and sensor and command effects.

Seeded and recorded, so that a draw can be repeated and a data set or a result says what it
was drawn from. The robustness experiment draws objects wider than the catalogue
(:class:`ObjectRanges`) and random feasible start/goal poses with it; ``collect`` and
``experiment`` randomise a trial's world with a :class:`Randomisation`: the object's properties
around its catalogue values (:class:`ObjectPerturbation`), the pads' gain and offset drift
(:class:`~slipmpc.sim.tactile.SensorDrift`) and the command latency, drawn per trial into a
:class:`TrialEffects`. The robot keeps what it knows of the object (its name, the catalogue's
mass, friction and safe force: the grasp force and the controllers' caps come from them); the
world simulates the drawn one.

Every range is ``(low, high)``, drawn uniformly; ``low == high`` is a fixed value. The draws of
one trial come from their own generator, in a fixed order whatever is randomised, so that a
property's draw does not change when another range is switched on or off.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from slipmpc.sim.env import MAX_LATENCY
from slipmpc.sim.objects import (
    MAX_GRIP_WIDTH,
    MIN_GRIP_WIDTH,
    SAFE_FORCE_RANGE,
    ObjectSpec,
    ObjectSpecError,
    read_toml_text,
)
from slipmpc.sim.tactile import SensorDrift
from slipmpc.sim.trajectories import WORKSPACE
from slipmpc.values import is_real

Range = tuple[float, float]


class RandomisationError(ValueError):
    """A range that is not a range, or one that takes an object out of what the world holds."""


def _check_range(owner: str, key: str, value: object, lo: float, hi: float, unit: str) -> Range:
    """``value`` as a ``(low, high)`` of finite floats within ``[lo, hi]``, low <= high."""
    allowed = f"a range (low, high) with {lo:g} <= low <= high <= {hi:g}{unit}"
    if isinstance(value, str | bytes) or not isinstance(value, Sequence) or len(value) != 2:
        raise RandomisationError(f"{owner}.{key} must be {allowed}, got {value!r}")
    a, b = value
    if not (is_real(a) and is_real(b) and math.isfinite(a) and math.isfinite(b)):
        raise RandomisationError(f"{owner}.{key} must be {allowed}, got {value!r}")
    a, b = float(a), float(b)
    if not lo <= a <= b <= hi:
        raise RandomisationError(f"{owner}.{key} must be {allowed}, got ({a:g}, {b:g})")
    return (a, b)


def _check_ranges(obj: object, bounds: Mapping[str, tuple[float, float, str]]) -> None:
    name = type(obj).__name__
    for key, (lo, hi, unit) in bounds.items():
        object.__setattr__(obj, key, _check_range(name, key, getattr(obj, key), lo, hi, unit))


@dataclass(frozen=True)
class ObjectRanges:
    """Uniform ranges of a box's properties (each ``(low, high)``).

    Attributes:
        length: m, the box's edge along the pads (x).
        width: m, along the grip axis (y).
        height: m (z).
        mass: kg.
        com_x: m, centre-of-mass offset along x from the box centre, clipped per draw to
            ±0.4 × the drawn length (the centre of mass stays inside the box whatever the
            length drawn with it).
        com_z: m, along z (negative: contents settled low), clipped to ±0.4 × the height.
        friction: μ of the pads on the packet.
        safe_force: N per finger.

    The defaults are wider than the catalogue in every property (catalogue: 7–13 × 3.5–6 ×
    12–25 cm, 0.11–0.53 kg, μ 0.5–0.7, 8–35 N).
    """

    length: Range = (0.05, 0.15)
    width: Range = (0.03, 0.065)
    height: Range = (0.10, 0.28)
    mass: Range = (0.08, 0.65)
    com_x: Range = (-0.012, 0.012)
    com_z: Range = (-0.05, 0.01)
    friction: Range = (0.4, 0.9)
    safe_force: Range = (8.0, 40.0)

    def __post_init__(self) -> None:
        _check_ranges(
            self,
            {
                "length": (0.03, 0.4, " m"),
                "width": (MIN_GRIP_WIDTH, MAX_GRIP_WIDTH, " m"),
                "height": (0.05, 0.4, " m"),
                "mass": (0.01, 2.0, " kg"),
                "com_x": (-0.2, 0.2, " m"),
                "com_z": (-0.2, 0.2, " m"),
                "friction": (0.05, 2.0, ""),
                "safe_force": (*SAFE_FORCE_RANGE, " N"),
            },
        )

    def draw(self, rng: np.random.Generator, name: str) -> ObjectSpec:
        """One box from the ranges (its COM clipped to ±0.4 × its edge: inside the box)."""
        size = (
            float(rng.uniform(*self.length)),
            float(rng.uniform(*self.width)),
            float(rng.uniform(*self.height)),
        )
        com = (
            float(np.clip(rng.uniform(*self.com_x), -0.4 * size[0], 0.4 * size[0])),
            0.0,
            float(np.clip(rng.uniform(*self.com_z), -0.4 * size[2], 0.4 * size[2])),
        )
        return ObjectSpec(
            name=name,
            size=size,
            mass=float(rng.uniform(*self.mass)),
            com_offset=com,
            friction=float(rng.uniform(*self.friction)),
            safe_force=float(rng.uniform(*self.safe_force)),
        )

    def to_dict(self) -> dict[str, Any]:
        """The ranges, for result files."""
        return asdict(self)


@dataclass(frozen=True)
class ObjectPerturbation:
    """Uniform ranges of how a trial's object differs from its catalogue values.

    Attributes:
        size: factor on each edge (drawn per axis).
        mass: factor.
        friction: factor on μ.
        safe_force: factor on the safe grip force.
        com_x: m added to the centre-of-mass offset along x.
        com_z: m added along z (the shifted COM is kept within 0.45 of the box's edge from
            its centre, as :class:`~slipmpc.sim.objects.ObjectSpec` requires).

    The defaults change nothing.
    """

    size: Range = (1.0, 1.0)
    mass: Range = (1.0, 1.0)
    friction: Range = (1.0, 1.0)
    safe_force: Range = (1.0, 1.0)
    com_x: Range = (0.0, 0.0)
    com_z: Range = (0.0, 0.0)

    def __post_init__(self) -> None:
        factor = (0.1, 10.0, " (a factor)")
        shift = (-0.1, 0.1, " m")
        _check_ranges(
            self,
            {
                "size": factor,
                "mass": factor,
                "friction": factor,
                "safe_force": factor,
                "com_x": shift,
                "com_z": shift,
            },
        )

    @property
    def active(self) -> bool:
        """Whether any range changes an object."""
        return self != ObjectPerturbation()

    def apply(self, obj: ObjectSpec, rng: np.random.Generator) -> ObjectSpec:
        """``obj`` with its properties drawn (same name); always seven draws from ``rng``."""
        size = tuple(float(s * rng.uniform(*self.size)) for s in obj.size)
        mass = float(obj.mass * rng.uniform(*self.mass))
        cx = obj.com_offset[0] + float(rng.uniform(*self.com_x))
        cz = obj.com_offset[2] + float(rng.uniform(*self.com_z))
        friction = float(obj.friction * rng.uniform(*self.friction))
        safe = float(obj.max_grip_force * rng.uniform(*self.safe_force))
        return self._spec(obj, (size[0], size[1], size[2]), mass, cx, cz, friction, safe)

    @staticmethod
    def _spec(
        obj: ObjectSpec,
        size: tuple[float, float, float],
        mass: float,
        cx: float,
        cz: float,
        friction: float,
        safe: float,
    ) -> ObjectSpec:
        lim_x, lim_z = 0.45 * size[0] * (1 - 1e-9), 0.45 * size[2] * (1 - 1e-9)
        com = (min(lim_x, max(-lim_x, cx)), obj.com_offset[1], min(lim_z, max(-lim_z, cz)))
        return ObjectSpec(obj.name, size, mass, com, friction, safe)

    def check(self, obj: ObjectSpec) -> None:
        """RandomisationError unless every draw for ``obj`` is an object the world holds
        (checked at both ends of the ranges: every limit is on one property)."""
        for end, which in ((0, "low"), (1, "high")):
            k_size, k_mass, k_mu, k_safe = (
                r[end] for r in (self.size, self.mass, self.friction, self.safe_force)
            )
            try:
                self._spec(
                    obj,
                    (obj.size[0] * k_size, obj.size[1] * k_size, obj.size[2] * k_size),
                    obj.mass * k_mass,
                    0.0,
                    0.0,
                    obj.friction * k_mu,
                    obj.max_grip_force * k_safe,
                )
            except ObjectSpecError as exc:
                raise RandomisationError(
                    f"the randomisation's factors at their {which} ends take {obj.name} out of "
                    f"the objects the world holds ({exc}); narrow the ranges"
                ) from None


@dataclass(frozen=True)
class TrialEffects:
    """One trial's drawn world: what differs from the nominal one (None / 0: nothing).

    Attributes:
        object: the object simulated (the robot still knows the nominal one).
        sensor: the pads' gain and offset drift.
        latency: s, the command latency.
    """

    object: ObjectSpec | None = None
    sensor: SensorDrift | None = None
    latency: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: ``object`` (its properties), ``sensor_gain`` and ``sensor_drift`` (per
        pad), ``command_latency_s``; None for what is not randomised."""
        return {
            "object": None if self.object is None else self.object.to_json(),
            "sensor_gain": None if self.sensor is None else list(self.sensor.gain),
            "sensor_drift": None if self.sensor is None else list(self.sensor.drift),
            "command_latency_s": self.latency,
        }


RANGE_KEYS: dict[str, str] = {
    "size": "factor on each edge",
    "mass": "factor",
    "friction": "factor",
    "safe_force": "factor",
    "com_x": "m added to the COM offset along x",
    "com_z": "m added along z",
    "gain": "factor on each pad's readings",
    "drift": "N/s, each pad's offset drift",
    "latency": "s, command latency",
}
"""The ranges a :class:`Randomisation` takes by name (CLI, TOML), with their units."""


@dataclass(frozen=True)
class Randomisation:
    """Domain randomisation of a sweep: ranges, and the seed of their draws.

    Attributes:
        object: the object's properties around its catalogue values.
        gain: per pad (drawn for each), factor on the readings.
        drift: per pad, N/s, the rate at which its offset drifts during the trial.
        latency: s, the command latency (0 to :data:`~slipmpc.sim.env.MAX_LATENCY`).
        seed: seeds every trial's draw, with the trial's own key.

    The defaults randomise nothing.
    """

    object: ObjectPerturbation = field(default_factory=ObjectPerturbation)
    gain: Range = (1.0, 1.0)
    drift: Range = (0.0, 0.0)
    latency: Range = (0.0, 0.0)
    seed: int = 0

    def __post_init__(self) -> None:
        if not isinstance(self.object, ObjectPerturbation):
            raise RandomisationError(
                f"Randomisation.object must be an ObjectPerturbation, got {self.object!r}"
            )
        _check_ranges(
            self,
            {
                "gain": (0.1, 10.0, " (a factor)"),
                "drift": (-10.0, 10.0, " N/s"),
                "latency": (0.0, MAX_LATENCY, " s"),
            },
        )
        s = self.seed
        if isinstance(s, bool) or not isinstance(s, int | np.integer) or s < 0:
            raise RandomisationError(f"the randomisation seed must be an integer >= 0, got {s!r}")
        object.__setattr__(self, "seed", int(s))

    def draw(self, obj: ObjectSpec, key: Sequence[int]) -> TrialEffects:
        """The effects of the trial whose key is ``key`` (integers >= 0) on nominal ``obj``:
        a function of ``(seed, key, obj)`` only."""
        rng = np.random.default_rng(np.random.SeedSequence([self.seed, *key]))
        drawn = self.object.apply(obj, rng)
        gain = (float(rng.uniform(*self.gain)), float(rng.uniform(*self.gain)))
        drift = (float(rng.uniform(*self.drift)), float(rng.uniform(*self.drift)))
        latency = float(rng.uniform(*self.latency))
        sensor_off = self.gain == (1.0, 1.0) and self.drift == (0.0, 0.0)
        return TrialEffects(
            object=drawn if self.object.active else None,
            sensor=None if sensor_off else SensorDrift(gain, drift),
            latency=latency,
        )

    def check(self, objects: Sequence[ObjectSpec]) -> None:
        """RandomisationError unless every draw for every object is one the world holds."""
        for o in objects:
            self.object.check(o)

    def to_dict(self) -> dict[str, Any]:
        """The ranges and the seed (the keys of :meth:`from_mapping`), for result files."""
        return {
            **asdict(self.object),
            "gain": self.gain,
            "drift": self.drift,
            "latency": self.latency,
            "seed": self.seed,
        }

    @classmethod
    def from_mapping(cls, spec: Mapping[str, Any], source: str = "randomisation") -> Randomisation:
        """From ``{name: [low, high] or a number}`` (names: :data:`RANGE_KEYS`, and ``seed``).

        Raises:
            RandomisationError: an unknown name or a bad range; the message lists the names.
        """
        unknown = sorted(set(spec) - {*RANGE_KEYS, "seed"})
        if unknown:
            names = ", ".join(f"{k} ({u})" for k, u in RANGE_KEYS.items())
            raise RandomisationError(
                f"{source}: unknown range(s) {unknown}; allowed: {names}, and seed"
            )

        def rng_of(k: str) -> Any:
            v = spec[k]
            return (v, v) if is_real(v) else v

        obj_keys = {f.name for f in fields(ObjectPerturbation)}
        try:
            return cls(
                object=ObjectPerturbation(**{k: rng_of(k) for k in spec if k in obj_keys}),
                **{k: rng_of(k) for k in spec if k in ("gain", "drift", "latency")},
                seed=spec.get("seed", 0),
            )
        except RandomisationError as exc:
            raise RandomisationError(f"{source}: {exc}") from None

    @classmethod
    def parse(cls, text: str, seed: int | None = None) -> Randomisation:
        """From the CLI: ``default`` (:data:`DEFAULT_RANDOMISATION`), a ``.toml`` file of
        ``name = [low, high]`` lines, or ``name=low:high,…`` (``name=value``: fixed);
        ``seed`` (if given) replaces the file's.

        Raises:
            RandomisationError: bad syntax, an unknown name or a bad range.
            OSError: the TOML file cannot be read.
        """
        text = text.strip()
        if text.lower() == "default":
            spec: dict[str, Any] = DEFAULT_RANDOMISATION.to_dict()
            source = "--randomise default"
        elif text.lower().endswith(".toml"):
            try:
                raw = read_toml_text(Path(text), "a randomisation file", RandomisationError)
                spec = tomllib.loads(raw)
            except tomllib.TOMLDecodeError as exc:
                raise RandomisationError(f"{text}: not valid TOML: {exc}") from None
            except OSError as exc:
                raise RandomisationError(f"{text}: cannot be read: {exc.strerror}") from None
            if not spec:
                raise RandomisationError(
                    f"{text}: names no range; give e.g. friction = [0.8, 1.2] (or leave out "
                    "--randomise)"
                )
            source = text
        else:
            spec, source = {}, "--randomise"
            for item in (i.strip() for i in text.split(",")):
                name, eq, value = item.partition("=")
                if name.strip() == "seed" and value.strip().isdigit():
                    spec["seed"] = int(value)
                    continue
                try:
                    if not eq:
                        raise ValueError
                    parts = [float(v) for v in value.split(":")]
                    if len(parts) not in (1, 2):
                        raise ValueError
                except ValueError:
                    raise RandomisationError(
                        f"--randomise: expected name=low:high (or name=value), comma-separated, "
                        f"e.g. friction=0.8:1.2,latency=0:0.02, or default, or a .toml file; "
                        f"got {item!r}"
                    ) from None
                if name.strip() in spec:  # a second value would silently win
                    raise RandomisationError(f"--randomise: {name.strip()!r} is given twice")
                spec[name.strip()] = parts[0] if len(parts) == 1 else parts
        if seed is not None:
            spec["seed"] = seed
        return cls.from_mapping(spec, source)


DEFAULT_RANDOMISATION = Randomisation(
    object=ObjectPerturbation(
        size=(0.95, 1.05),
        mass=(0.8, 1.2),
        friction=(0.8, 1.2),
        safe_force=(0.8, 1.2),
        com_x=(-0.005, 0.005),
        com_z=(-0.01, 0.01),
    ),
    gain=(0.9, 1.1),
    drift=(-0.005, 0.005),
    latency=(0.0, 0.02),
)
"""``--randomise default``: moderate ranges around the catalogue (±20 % mass, friction and safe
force, ±5 % size, COM shifts of 5–10 mm), pads off by ±10 % in gain and drifting by up to
5 mN/s (0.3 N/min), and up to 20 ms of command latency (Franka's interface adds 1–3 ms; a
controller's compute and transport the rest)."""


def random_pose_pair(
    rng: np.random.Generator, min_distance: float = 0.25, max_distance: float = 0.6
) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """A start and a goal position (m) in the workspace of the random motions
    (:data:`~slipmpc.sim.trajectories.WORKSPACE`), ``min_distance`` to ``max_distance`` apart,
    at the same height (the task motions run horizontally; TM-3 adds its own arc)."""
    lo = np.array([w[0] for w in WORKSPACE])
    hi = np.array([w[1] for w in WORKSPACE])
    for _ in range(1000):
        a = rng.uniform(lo, hi)
        b = rng.uniform(lo, hi)
        b[2] = a[2]
        if min_distance <= float(np.linalg.norm(b - a)) <= max_distance:
            return (float(a[0]), float(a[1]), float(a[2])), (float(b[0]), float(b[1]), float(b[2]))
    raise RuntimeError("no start/goal pair at the requested distance in the workspace")


__all__ = [
    "DEFAULT_RANDOMISATION",
    "RANGE_KEYS",
    "ObjectPerturbation",
    "ObjectRanges",
    "Randomisation",
    "RandomisationError",
    "Range",
    "TrialEffects",
    "random_pose_pair",
]
