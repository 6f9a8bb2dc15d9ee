"""Box-shaped objects grasped from the top: the paper's training/test sets and user specs.

Frames and units
----------------
Every object is a solid box described in its own frame, which at grasp time is aligned
with the hand: ``x`` is the horizontal axis in the plane of the finger pads, ``y`` is the
axis along which the fingers close (the *grip axis*; in-hand rotation is measured about
it) and ``z`` points up. ``size`` is the full edge length ``[x, y, z]`` in metres,
``mass`` in kilograms, ``com_offset`` ``[x, y, z]`` in metres from the box centre (a box
whose contents settled at the bottom has a negative ``z`` offset) and ``friction`` the
Coulomb coefficient μ between the object's surface and the tactile pads.

The catalogue holds analogues of the supermarket packets of the paper (Supplementary Table
2), set from physical properties only, never from how they behave in a trial: the dimensions
of the real packets, the mass of their contents and packaging, a centre of mass lowered by
contents that settle in a part-full box, a friction coefficient for silicone skin on the
packet's board (printed folding carton 0.6, varnished or glossy print 0.5–0.55, matte board
0.7; published values for silicone on paperboard span about 0.5–1.0) and a safe grip force:
the largest force per finger under a 19 mm pad that does not dent the packet or break what is
inside (crackers and soft cakes 8–15 N, a contents-supported panel 20–25 N, a dense full
packet 30–35 N). docs/simulation.md gives the reasoning per object.

Objects without a ``safe_force`` (user TOML files written before the field existed) get
:func:`default_safe_force`: the denser the packet, the more its contents carry the panel.
"""

from __future__ import annotations

import math
import os
import stat
import tomllib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from slipmpc.contract import MHZ2_MAX_FORCE
from slipmpc.result_files import file_kind
from slipmpc.values import is_real

#: Largest object width along the grip axis that fits between the open fingers (m).
MAX_GRIP_WIDTH = 0.075
#: Smallest object width the closed fingers can still squeeze (m).
MIN_GRIP_WIDTH = 0.01

#: Longest object name (characters).
MAX_NAME_LENGTH = 100
#: Largest object TOML file read (bytes): a few objects take a few hundred.
MAX_TOML_BYTES = 1 << 20

OBJECT_KEYS: tuple[str, ...] = ("name", "size", "mass", "com_offset", "friction", "safe_force")
#: Range of safe grip forces, N per finger: from a hollow panel to a packet a pad cannot dent.
SAFE_FORCE_RANGE = (5.0, 60.0)
GENTLE_GRIP_MARGIN = 1.4
"""The gentle grasp's margin over the least force that holds an object at rest: people keep
a margin of this order (10–40 %) above the slip force of what they hold."""
GRAVITY = 9.81  # m/s²


def default_safe_force(size: tuple[float, float, float], mass: float) -> float:
    """The safe grip force (N per finger) of a packet described by its size (m) and mass (kg)
    only: 10 N for an empty carton panel, up to 40 N for a packet whose contents are as dense as
    sugar or rice (600 kg/m³ and more) and carry the pad's load."""
    density = mass / (size[0] * size[1] * size[2])
    return round(10.0 + 30.0 * min(1.0, density / 600.0), 1)


class ObjectSpecError(ValueError):
    """An object name is unknown or an object specification is invalid."""


def canonical_name(name: str) -> str:
    """The key object names are compared by: case, spaces and punctuation ignored
    ("Cup-a-Soup" == "cup_a_soup" == "CupASoup"). Lookup, duplicate checks, data set filters
    and the train/test split all use it, so that they agree on which names are one object."""
    return "".join(ch for ch in str(name).casefold() if ch.isalnum())


@dataclass(frozen=True)
class ObjectSpec:
    """A box-shaped object.

    Attributes:
        name: identifier (also the HDF5 attribute ``object``).
        size: full box edge lengths ``(x, y, z)`` in m; ``y`` is the grip axis.
        mass: kg.
        com_offset: centre of mass ``(x, y, z)`` in m relative to the box centre.
        friction: Coulomb friction coefficient μ against the finger pads.
        safe_force: the largest grip force per finger (N) the packet takes without damage;
            None: :func:`default_safe_force` (see :attr:`max_grip_force`).
    """

    name: str
    size: tuple[float, float, float]
    mass: float
    com_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    friction: float = 0.6
    safe_force: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not canonical_name(self.name):
            # Names are compared by their letters and digits (canonical_name): "!!!" has none.
            raise ObjectSpecError(
                f"object name must be a string with a letter or digit, got {self.name!r}"
            )
        if not self.name.isprintable() or len(self.name) > MAX_NAME_LENGTH:
            # Echoed to terminals and stored in HDF5 attributes: an escape sequence in a name
            # recoloured the terminal, a long one overflows an attribute.
            raise ObjectSpecError(
                f"object name must be printable text (no control characters, tabs or line "
                f"breaks) of at most {MAX_NAME_LENGTH} characters, got {self.name!r}"
            )
        size = _vec3(self.name, "size", self.size)
        com = _vec3(self.name, "com_offset", self.com_offset)
        object.__setattr__(self, "size", size)
        object.__setattr__(self, "com_offset", com)
        if any(s <= 0.0 for s in size):
            raise ObjectSpecError(f"{self.name}: size must be positive in every axis, got {size}")
        if not MIN_GRIP_WIDTH <= size[1] <= MAX_GRIP_WIDTH:
            raise ObjectSpecError(
                f"{self.name}: size[1] (width along the grip axis) = {size[1]} m must lie in "
                f"[{MIN_GRIP_WIDTH}, {MAX_GRIP_WIDTH}] m to fit the gripper"
            )
        if size[2] < 0.05 or size[0] < 0.03:
            raise ObjectSpecError(
                f"{self.name}: the box must be at least 0.03 m long (x) and 0.05 m tall (z) "
                f"for the 4x4 pad to grasp it from the top, got size {size}"
            )
        if max(size) > 0.4:
            raise ObjectSpecError(f"{self.name}: size {size} exceeds 0.4 m in some axis")
        mass = _finite(self.name, "mass", self.mass, "in [0.01, 2.0] kg")
        if not 0.01 <= mass <= 2.0:
            raise ObjectSpecError(f"{self.name}: mass = {mass} kg must lie in [0.01, 2.0] kg")
        object.__setattr__(self, "mass", mass)
        for axis, (c, s) in enumerate(zip(com, size, strict=True)):
            if abs(c) > 0.45 * s:
                raise ObjectSpecError(
                    f"{self.name}: com_offset[{axis}] = {c} m must stay inside the box "
                    f"(|offset| <= 0.45 * size[{axis}] = {0.45 * s:.4f} m)"
                )
        mu = _finite(self.name, "friction", self.friction, "in [0.05, 2.0]")
        if not 0.05 <= mu <= 2.0:
            raise ObjectSpecError(f"{self.name}: friction = {mu} must lie in [0.05, 2.0]")
        object.__setattr__(self, "friction", mu)
        if self.safe_force is not None:
            f = _finite(
                self.name,
                "safe_force",
                self.safe_force,
                f"in [{SAFE_FORCE_RANGE[0]}, {SAFE_FORCE_RANGE[1]}] N",
            )
            lo, hi = SAFE_FORCE_RANGE
            if not lo <= f <= hi:
                raise ObjectSpecError(
                    f"{self.name}: safe_force = {f} N must lie in [{lo}, {hi}] N per finger"
                )
            object.__setattr__(self, "safe_force", f)

    @property
    def gentle_grip_force(self) -> float:
        """N per finger, the gentle grasp the trials hold the object with: the least force that
        keeps it from sliding out at rest, ``m g / (2 μ)`` (two pads), times
        :data:`GENTLE_GRIP_MARGIN`; never below 1 N, and never above the object's safe force
        (:attr:`max_grip_force`: a careful grasp does not crush what it holds, so an object
        that needs nearly its safe force to hold gets less margin)."""
        gentle = max(1.0, GENTLE_GRIP_MARGIN * self.mass * GRAVITY / (2.0 * self.friction))
        return min(gentle, self.max_grip_force)

    @property
    def max_grip_force(self) -> float:
        """The safe grip force per finger, N: ``safe_force``, else :func:`default_safe_force`."""
        if self.safe_force is not None:
            return self.safe_force
        return default_safe_force(self.size, self.mass)

    def inertia(self) -> tuple[float, float, float]:
        """Principal moments of inertia (kg m²) of the box about its centre of mass.

        A uniform box's moments about its centre, shrunk the further the centre of mass lies
        off the centre (``max(0.2, 1 - 2 |offset / size|)``): contents that have settled to
        one side are more compact than a uniform fill, so they resist turning less.
        """
        x, y, z = self.size
        m = self.mass
        cx, cy, cz = self.com_offset
        ixx = m * (y * y + z * z) / 12.0
        iyy = m * (x * x + z * z) / 12.0
        izz = m * (x * x + y * y) / 12.0
        # The distribution that shifts the COM is more compact than a uniform fill: shrink
        # the moments accordingly (never below 20 % of the uniform value).
        shrink = max(0.2, 1.0 - 2.0 * math.sqrt((cx / x) ** 2 + (cy / y) ** 2 + (cz / z) ** 2))
        return (ixx * shrink, iyy * shrink, izz * shrink)

    def to_attrs(self) -> dict[str, Any]:
        """Flat, HDF5-attribute friendly dict of the specification."""
        return {
            "name": self.name,
            "size": np.asarray(self.size, dtype=np.float64),
            "mass": float(self.mass),
            "com_offset": np.asarray(self.com_offset, dtype=np.float64),
            "friction": float(self.friction),
            "safe_force": float(self.max_grip_force),
        }

    def to_json(self) -> dict[str, Any]:
        """The specification as plain JSON values (the keys of :meth:`from_mapping`)."""
        return {
            "name": self.name,
            "size": list(self.size),
            "mass": self.mass,
            "com_offset": list(self.com_offset),
            "friction": self.friction,
            "safe_force": self.max_grip_force,
        }

    @classmethod
    def from_mapping(cls, spec: Mapping[str, Any], source: str = "spec") -> ObjectSpec:
        """Build from a dict with keys ``name, size, mass`` and optional ``com_offset, friction,
        safe_force``.

        Raises:
            ObjectSpecError: on unknown or missing keys, or on invalid values; the message
                lists the allowed keys.
        """
        if not isinstance(spec, Mapping):
            raise ObjectSpecError(f"{source}: an object spec must be a table/dict, got {spec!r}")
        unknown = sorted(set(spec) - set(OBJECT_KEYS))
        if unknown:
            raise ObjectSpecError(
                f"{source}: unknown key(s) {unknown}; allowed keys are {list(OBJECT_KEYS)}"
            )
        missing = [k for k in ("name", "size", "mass") if k not in spec]
        if missing:
            raise ObjectSpecError(
                f"{source}: missing required key(s) {missing}; required: ['name', 'size', "
                f"'mass'], optional: ['com_offset', 'friction', 'safe_force']"
            )
        return cls(
            name=spec["name"],
            size=spec["size"],
            mass=spec["mass"],
            com_offset=spec.get("com_offset", (0.0, 0.0, 0.0)),
            friction=spec.get("friction", 0.6),
            safe_force=spec.get("safe_force"),
        )


def _finite(name: str, key: str, value: Any, allowed: str = "") -> float:
    """``value`` as a float; ``allowed`` (e.g. "in [0.01, 2.0] kg") completes the messages."""
    what = f"a finite number {allowed}".rstrip()
    if not is_real(value):
        raise ObjectSpecError(f"{name}: {key} must be {what}, got {value!r}")
    try:
        v = float(value)
    except OverflowError:  # an integer beyond the float range (TOML integers are unbounded)
        v = math.inf
    if not math.isfinite(v):
        raise ObjectSpecError(f"{name}: {key} must be {what}, got {v}")
    return v


def _vec3(name: str, key: str, value: Any) -> tuple[float, float, float]:
    # An ordered sequence only: a set's order is its hashes', not the one written.
    if isinstance(value, str | bytes) or not isinstance(value, Sequence | np.ndarray):
        raise ObjectSpecError(
            f"{name}: {key} must be a list [x, y, z] of numbers (in that order), got {value!r}"
        )
    items = list(value)
    if len(items) != 3:
        raise ObjectSpecError(
            f"{name}: {key} must have exactly 3 entries [x, y, z], got {len(items)}"
        )
    x, y, z = (_finite(name, f"{key}[{i}]", v) for i, v in enumerate(items))
    return (x, y, z)


# Columns: size [x, y(grip), z] m, mass kg (contents + board), com_offset [x, y, z] m,
# friction (silicone on the packet's board), safe grip force N per finger.
_TRAIN: tuple[ObjectSpec, ...] = (
    # 125 g of breadsticks in a tall carton; sticks snap under a hard squeeze
    ObjectSpec("BreadSticks", (0.070, 0.040, 0.220), 0.150, (0.004, 0.0, -0.020), 0.60, 15.0),
    # a 500 g box of powder, nearly full: the contents carry the panel
    ObjectSpec("Cornflour", (0.100, 0.055, 0.160), 0.530, (0.000, 0.0, -0.010), 0.60, 35.0),
    # 125 g of thin crackers in a glossy carton; they crack easily
    ObjectSpec("RavitaThins", (0.100, 0.045, 0.200), 0.150, (-0.004, 0.0, -0.030), 0.55, 12.0),
    # a 320 g roll of chilled pastry in matte board; it dents before it breaks
    ObjectSpec("PuffPastry", (0.120, 0.040, 0.180), 0.340, (0.006, 0.0, -0.010), 0.70, 25.0),
    # 125 g of grissini, a tall light carton; sticks snap
    ObjectSpec("Grissini", (0.080, 0.035, 0.250), 0.140, (0.004, 0.0, -0.040), 0.60, 12.0),
    # a 128 g bag of batter mix, half full
    ObjectSpec("BatterMix", (0.100, 0.040, 0.150), 0.150, (0.005, 0.0, -0.025), 0.60, 20.0),
    # ten soft cakes (122 g) in a glossy carton; the cakes dent
    ObjectSpec("JaffaCake", (0.070, 0.055, 0.200), 0.140, (-0.004, 0.0, 0.000), 0.50, 10.0),
    # a tissue box: hollow, its panel dents under a small load
    ObjectSpec("Kleenex", (0.110, 0.060, 0.120), 0.110, (0.000, 0.0, 0.005), 0.70, 8.0),
    # 200 g of crackers, part full
    ObjectSpec("Cheezeit", (0.130, 0.045, 0.190), 0.230, (0.008, 0.0, -0.020), 0.55, 15.0),
    # 500 g of rice in a full carton
    ObjectSpec("Rice", (0.090, 0.055, 0.170), 0.530, (0.000, 0.0, -0.020), 0.60, 35.0),
)
_TEST: tuple[ObjectSpec, ...] = (
    # four soup sachets (93 g) in a carton with head space
    ObjectSpec("CupASoup", (0.080, 0.055, 0.120), 0.110, (0.000, 0.0, -0.010), 0.55, 15.0),
    # 200 g of water crackers, glossy carton; they crack
    ObjectSpec("Carrs", (0.100, 0.040, 0.170), 0.220, (0.005, 0.0, -0.020), 0.55, 12.0),
    # 500 g of sugar cubes in a part-full carton: dense, low centre of mass
    ObjectSpec("Domino", (0.120, 0.050, 0.180), 0.500, (0.004, 0.0, -0.030), 0.60, 30.0),
)

#: The ten training objects, by name.
TRAIN_OBJECTS: dict[str, ObjectSpec] = {o.name: o for o in _TRAIN}
#: The three held-out test objects, by name.
TEST_OBJECTS: dict[str, ObjectSpec] = {o.name: o for o in _TEST}
#: All thirteen catalogue objects.
ALL_OBJECTS: dict[str, ObjectSpec] = {**TRAIN_OBJECTS, **TEST_OBJECTS}
#: Names accepted as object *sets* by :func:`resolve_objects`.
OBJECT_SETS: tuple[str, ...] = ("train", "test", "all")


_BY_NORM: dict[str, ObjectSpec] = {canonical_name(k): v for k, v in ALL_OBJECTS.items()}


def hold_error(obj: ObjectSpec, gripper_max: float = MHZ2_MAX_FORCE) -> str:
    """Why a two-pad grasp cannot hold ``obj`` even at rest ('' when it can): its weight
    ``m g`` beyond the friction ``2 μ F`` of the pads at the largest grip force allowed, ``F``:
    the object's safe force (:attr:`ObjectSpec.max_grip_force`), at most the gripper's limit
    ``gripper_max`` (N per finger; default the force-controlled gripper's,
    :data:`~slipmpc.contract.MHZ2_MAX_FORCE`)."""
    force = min(obj.max_grip_force, gripper_max)
    weight = obj.mass * GRAVITY
    hold = 2.0 * obj.friction * force
    if weight <= hold:
        return ""
    limit = (
        f"its safe force {obj.max_grip_force:g} N"
        if obj.max_grip_force <= gripper_max
        else f"the gripper's limit {gripper_max:g} N (below its safe force)"
    )
    need = weight / (2.0 * obj.friction)  # the force that would hold it at this friction
    firmer = f" or a safe force >= {need:.3g} N" if need <= gripper_max else ""
    return (
        f"{obj.name!r}: the grasp cannot hold it: its weight {weight:.3g} N ({obj.mass:g} kg) "
        f"exceeds the friction of two pads at the largest grip force allowed, 2 x mu "
        f"{obj.friction:g} x {force:g} N ({limit}) = {hold:.3g} N; allowed at this friction "
        f"and force: mass <= {hold / GRAVITY:.3g} kg, or at this mass: friction >= "
        f"{weight / (2.0 * force):.3g}{firmer}"
    )


def check_holdable(objects: Iterable[ObjectSpec]) -> None:
    """Refuse objects a grasp cannot hold (:func:`hold_error`), before any trial.

    Raises:
        ObjectSpecError: the first such object, with the reason.
    """
    for obj in objects:
        why = hold_error(obj)
        if why:
            raise ObjectSpecError(why)


def get_object(name: str) -> ObjectSpec:
    """Look up a catalogue object by name (case, spaces, dashes and underscores ignored).

    Raises:
        ObjectSpecError: the name is unknown; the message lists the valid names.
    """
    if not isinstance(name, str):
        raise ObjectSpecError(f"object name must be a string, got {name!r}")
    try:
        return _BY_NORM[canonical_name(name)]
    except KeyError:
        valid = sorted(ALL_OBJECTS)
        raise ObjectSpecError(f"unknown object {name!r}; valid names: {valid}") from None


def read_toml_text(
    p: Path, what: str = "an object file", error: type[ValueError] = ObjectSpecError
) -> str:
    """The text of a small TOML file (``what`` names it in errors): a regular file (a FIFO or a
    device blocked the reader, or never ended), at most :data:`MAX_TOML_BYTES`, UTF-8.

    Raises:
        error: any of these is not so (``OSError`` for a file that cannot be opened).
    """
    fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)  # a FIFO does not block here
    try:
        st = os.fstat(fd)
    except BaseException:
        os.close(fd)
        raise
    if not stat.S_ISREG(st.st_mode):
        os.close(fd)
        kind = file_kind(st.st_mode)
        raise error(f"{p}: is {kind}; {what} is a regular TOML file")
    with open(fd, "rb") as f:
        data = f.read(MAX_TOML_BYTES + 1)
    if len(data) > MAX_TOML_BYTES:
        raise error(f"{p}: larger than {MAX_TOML_BYTES} bytes; {what} is a small TOML file")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{p}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None


def load_objects_toml(path: str | Path) -> list[ObjectSpec]:
    """Read user objects from a TOML file.

    Either one object at the top level (keys ``name``, ``size``, ``mass``, optional
    ``com_offset``, ``friction``, ``safe_force``) or several as an array of tables
    ``[[object]]``::

        [[object]]
        name = "Tea"
        size = [0.08, 0.05, 0.15]
        mass = 0.25
        com_offset = [0.0, 0.0, -0.02]
        friction = 0.6
        safe_force = 20.0   # N per finger; default: default_safe_force(size, mass)

    Raises:
        ObjectSpecError: unreadable TOML, unknown/missing keys or invalid values.
        FileNotFoundError: the file does not exist.
    """
    p = Path(path)
    try:
        doc = tomllib.loads(read_toml_text(p))
    except tomllib.TOMLDecodeError as exc:
        raise ObjectSpecError(f"{p}: not valid TOML: {exc}") from exc
    except RecursionError:  # tomllib recurses into nested arrays and tables
        raise ObjectSpecError(f"{p}: not valid TOML: nested too deeply") from None
    if "object" in doc:
        extra = sorted(set(doc) - {"object"})
        if extra:
            raise ObjectSpecError(
                f"{p}: with [[object]] tables no other top-level keys are allowed, got {extra}"
            )
        tables = doc["object"]
        if not isinstance(tables, list) or not tables:
            raise ObjectSpecError(f"{p}: 'object' must be a non-empty array of tables [[object]]")
        specs = [ObjectSpec.from_mapping(t, f"{p}[object {i}]") for i, t in enumerate(tables)]
    else:
        specs = [ObjectSpec.from_mapping(doc, str(p))]
    for spec in specs:
        known = _BY_NORM.get(canonical_name(spec.name))
        if known is not None and known != spec:
            # Names identify objects: results are labelled by them and the test objects are
            # held out of training by name, so "Domino" with other parameters would pass as it.
            raise ObjectSpecError(
                f"{p}: object {spec.name!r} has the name of the catalogue's {known.name!r} but "
                f"other parameters; give it a name of its own (names are compared ignoring "
                f"case and punctuation)"
            )
    return specs


def resolve_objects(selection: str) -> list[ObjectSpec]:
    """Turn a CLI-style selection into object specs.

    ``selection`` is ``"train"``, ``"test"``, ``"all"``, a comma-separated list of catalogue
    names, or the path of a ``.toml`` file of user objects (items may be mixed:
    ``"Rice,my_objects.toml"``).

    Raises:
        ObjectSpecError: empty selection or unknown name (the message lists valid names).
    """
    items = [s.strip() for s in selection.split(",")]
    if not any(items) or not all(items):  # "" or "Domino,,Carrs": a name left out by mistake
        what = "empty object selection" if not any(items) else "an empty name in"
        raise ObjectSpecError(
            f"{what} {selection!r}; use one of {list(OBJECT_SETS)} or names from "
            f"{sorted(ALL_OBJECTS)}, separated by single commas"
        )
    out: list[ObjectSpec] = []
    for item in items:
        low = item.lower()
        if low == "train":
            out.extend(TRAIN_OBJECTS.values())
        elif low == "test":
            out.extend(TEST_OBJECTS.values())
        elif low == "all":
            out.extend(ALL_OBJECTS.values())
        elif low.endswith(".toml"):
            out.extend(load_objects_toml(item))
        else:
            try:
                out.append(get_object(item))
            except ObjectSpecError as exc:  # a selection takes sets and files too: say so
                raise ObjectSpecError(
                    f"{exc} (or a set: {list(OBJECT_SETS)}, or a TOML file of user objects)"
                ) from None
    seen: dict[str, ObjectSpec] = {}
    for o in out:
        key = canonical_name(o.name)  # "domino" in a TOML file is the catalogue's Domino
        if key in seen and seen[key] != o:
            raise ObjectSpecError(
                f"two different objects share the name {o.name!r} (names are compared "
                f"ignoring case and punctuation: {seen[key].name!r})"
            )
        seen[key] = o
    return list(seen.values())
