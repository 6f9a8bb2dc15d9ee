"""4 × 4 triaxial tactile pads (uSkin-like): taxels on a compliant skin, and their frames.

The pad
-------
A uSkin taxel is a magnet embedded in soft silicone above a 3-axis Hall sensor: what it
measures is the elastomer's deformation. Each finger carries ``ROWS × COLS = 4 × 4`` taxels on
a square grid of pitch :attr:`PadConfig.pitch` centred on the pad centre (the hand's TCP
height). In the ``compliant`` pad (the default) every taxel is a light sphere on its own
tangential mount, two slide joints in the pad plane with a stiffness and damping standing for
the silicone cell (:class:`PadConfig`; values argued in docs/simulation.md): a loaded grasp is
then a distributed compliant patch, so an object first turns elastically, the outer taxels
reach their friction limit and slide while the inner ones still stick (incipient slip), and
only then does the whole patch slide. The ``rigid`` pad (the earlier model, kept for
comparison) fixes the spheres to the finger.

Frames, signs and units of a frame (what :meth:`TactileReader.read` returns)
----------------------------------------------------------------------------
Values are in newtons: the force the *object applies to the pad* at each taxel, expressed
in the finger's sensor frame

* ``z`` (normal) points from the contact surface *into* the pad, so the normal value is
  **positive when the taxel is pressed** and ≈ 0 (only noise + offset) when free;
* ``y`` (shear y) points along the finger towards its tip (for the top grasp: down,
  away from the palm);
* ``x`` (shear x) = ``y × z`` (right-handed). For the finger on the hand's ``+y`` side
  (``finger 0``, "left") it is the hand's ``−x`` axis, for the finger on the ``−y`` side
  (``finger 1``) the hand's ``+x`` axis: the two pads are mirror images, as two sensors
  mounted face to face are.

Shear is what the Hall sensor reads: the mount's deflection times its stiffness (compliant
pad), i.e. the elastic force with which the skin holds the object back; the rigid pad reports
the contact's friction force instead. A shear value grows positive when the object drags the
skin along ``+x`` of a pad and reverses with the direction of slip; an in-hand rotation about
the grip axis gives a shear pattern that circulates about the pad centre. Normal is the
contact's normal load on the taxel.

Taxel order within a finger's 48 values: ``[taxel0.x, taxel0.y, taxel0.z, taxel1.x, …]``,
taxel ``k = row * 4 + col``; ``row`` runs along the sensor ``y`` (row 0 nearest the palm),
``col`` along the sensor ``x`` (col 0 at the most negative sensor ``x``).

What a frame is in time
-----------------------
A uSkin streams at about 100 Hz; a controller running at 20 Hz takes the newest sample it
has. So the frame observed at the end of a control period is the sample taken at the last
100 Hz instant at least :attr:`TactileConfig.latency` (default 10 ms, one sample of transport
and processing) before it — a snapshot, not a period mean: the snapshot is what a driver that
keeps the latest message delivers, and averaging would hide the fast shear changes of
incipient slip.

Sensor effects (seeded): a per-trial constant offset per channel (σ ``offset_std``) and
white noise per sample (σ ``noise_std``), like the drift and noise of a real uSkin. A trial may
add a calibration error (:class:`SensorDrift`, off by default): a gain per pad and an offset per
pad that drifts at a constant rate from the trial's reset (the sensor tared before the grasp).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from slipmpc.contract import TACTILE_DIM

ROWS = 4
COLS = 4
TAXELS = ROWS * COLS
#: values per finger frame: (shear x, shear y, normal z) × 16
FRAME_SIZE = TACTILE_DIM
FINGERS = 2
PAD_KINDS: tuple[str, ...] = ("compliant", "rigid")


@dataclass(frozen=True)
class PadConfig:
    """Geometry and mechanics of one 4 × 4 pad.

    Attributes:
        kind: ``compliant`` (taxels on tangential springs, the default) or ``rigid`` (taxels
            fixed to the finger).
        pitch: taxel spacing, m (uSkin XR1944: 4.7 mm).
        taxel_radius: radius of each taxel's contact sphere, m.
        shear_stiffness: tangential stiffness of one taxel's mount, N/m: the silicone cell in
            simple shear, ``k = G·A/h`` (G the shear modulus, A = pitch², h the skin
            thickness); 500 N/m is G ≈ 50 kPa (a Dragon Skin 10-class silicone) over 22 mm² and
            2.2 mm.
        loss_factor: the silicone's loss tangent tan δ (0.1–0.3 for soft silicones): the
            mount's damping is ``k·tan δ / ω`` at ``sway_frequency``.
        sway_frequency: Hz, the frequency the damping is matched at: that of a packet swaying
            on the pads about the grip axis (1–3 Hz), the motion the skin's loss must damp.
        taxel_mass: kg, each taxel's moving mass (magnet and the silicone above it).
    """

    kind: Literal["compliant", "rigid"] = "compliant"
    pitch: float = 0.0047
    taxel_radius: float = 0.0021
    shear_stiffness: float = 500.0
    loss_factor: float = 0.2
    sway_frequency: float = 2.0
    taxel_mass: float = 0.001

    def __post_init__(self) -> None:
        if self.kind not in PAD_KINDS:
            raise ValueError(f"PadConfig.kind must be one of {list(PAD_KINDS)}, got {self.kind!r}")
        keys = ("pitch", "taxel_radius", "shear_stiffness", "loss_factor", "sway_frequency")
        for key in (*keys, "taxel_mass"):
            v = getattr(self, key)
            if not (isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)):
                raise ValueError(f"PadConfig.{key} must be a finite number, got {v!r}")
            if v < 0.0 or (v == 0.0 and key != "loss_factor"):
                raise ValueError(f"PadConfig.{key} must be > 0, got {v!r}")
        if 2.0 * self.taxel_radius > self.pitch:
            raise ValueError(
                f"PadConfig: taxels of radius {self.taxel_radius} m overlap at pitch {self.pitch} m"
            )

    @property
    def damping(self) -> float:
        """N s/m, each mount's damping (``k·tan δ / (2π f_sway)``)."""
        return self.shear_stiffness * self.loss_factor / (2.0 * math.pi * self.sway_frequency)

    @property
    def side(self) -> float:
        """m, the edge of the taxel grid's footprint (4 × pitch)."""
        return COLS * self.pitch


def taxel_grid(pitch: float = PadConfig().pitch) -> NDArray[np.float64]:
    """Taxel centres in sensor (x, y) pad coordinates, m, shape [16, 2]; order k = row*4 + col."""
    offs = (np.arange(COLS) - (COLS - 1) / 2.0) * pitch
    rows = (np.arange(ROWS) - (ROWS - 1) / 2.0) * pitch
    return np.array([(offs[c], rows[r]) for r in range(ROWS) for c in range(COLS)])


def taxel_name(finger: int, k: int) -> str:
    """Geom name of taxel ``k`` (0..15) on ``finger`` (0 = left/+y, 1 = right/−y)."""
    return f"taxel_f{finger}_{k:02d}"


@dataclass(frozen=True)
class TactileConfig:
    """The pads and the sensor's effects.

    Attributes:
        pad: geometry and mechanics of the pads.
        noise_std: white noise σ per channel and sample, N.
        offset_std: σ of the per-trial constant offset per channel, N.
        sample_rate: Hz, the sensor's sampling rate (uSkin: about 100 Hz).
        latency: s, the least age of the sample a frame holds (transport and processing).
            A frame never holds a sample from before its own control period: a latency or
            sample interval longer than the period is cut to it (with 10 ms periods, as
            ``slipmpc sim-check`` observes, the default 10 ms holds the period's first state).
    """

    pad: PadConfig = field(default_factory=PadConfig)
    noise_std: float = 0.01
    offset_std: float = 0.02
    sample_rate: float = 100.0
    latency: float = 0.01

    def __post_init__(self) -> None:
        for key in ("noise_std", "offset_std", "latency"):
            v = getattr(self, key)
            if not (isinstance(v, int | float) and np.isfinite(v) and v >= 0.0):
                raise ValueError(f"TactileConfig.{key} must be a finite number >= 0, got {v!r}")
        v = self.sample_rate
        if not (isinstance(v, int | float) and np.isfinite(v) and v > 0.0):
            raise ValueError(f"TactileConfig.sample_rate must be a finite number > 0, got {v!r}")

    def sample_step(self, substeps: int, timestep: float) -> int:
        """The physics state, counted in steps from the start of a control period of
        ``substeps`` steps of ``timestep`` s (``substeps``: its end), that the frame samples.

        Sample instants fall every ``1 / sample_rate`` s counted back from the period's end
        (a 50 ms period holds five 100 Hz samples); the frame holds the newest one at least
        ``latency`` old, and never one from before the period.
        """
        sample = 1.0 / self.sample_rate
        age = math.ceil(self.latency / sample - 1e-9) * sample  # whole samples back
        back = round(min(age, (substeps - 1) * timestep) / timestep)
        return substeps - back


@dataclass(frozen=True)
class SensorDrift:
    """One trial's calibration error of the pads (domain randomisation; off unless given).

    A sample is ``gain_f × clean + drift_f × t + offset + noise`` on every channel of pad
    ``f``, ``t`` the time since the trial's reset (s): a pad whose sensitivity is off (skin
    thickness, magnet strength) and whose zero creeps (temperature, silicone creep), as a
    whole, on top of the per-channel offset and noise of :class:`TactileConfig`.

    Attributes:
        gain: per pad (finger 0, finger 1), factor > 0.
        drift: per pad, N/s.
    """

    gain: tuple[float, float] = (1.0, 1.0)
    drift: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        for key, positive in (("gain", True), ("drift", False)):
            v = getattr(self, key)
            ok = (
                isinstance(v, tuple | list)
                and len(v) == FINGERS
                and all(isinstance(x, int | float) and not isinstance(x, bool) for x in v)
                and all(math.isfinite(x) and (x > 0.0 or not positive) for x in v)
            )
            if not ok:
                rule = "finite numbers > 0" if positive else "finite numbers (N/s)"
                raise ValueError(f"SensorDrift.{key} must be two {rule}, one per pad, got {v!r}")
            object.__setattr__(self, key, (float(v[0]), float(v[1])))


class TactileReader:
    """Turns the pads' sensors into two 48-value frames.

    Args:
        force_adr: start index in ``data.sensordata`` of each taxel's contact-force sensor
            (3 values, world axes), shape [2, 16] (finger, taxel).
        config: pad and sensor-effect parameters.
        deflection_adr: compliant pads: index in ``data.sensordata`` of each taxel mount's
            deflection (``jointpos`` sensors, m) along the hand's x and z axes, shape
            [2, 16, 2]; None for rigid pads.
    """

    def __init__(
        self,
        force_adr: NDArray[np.int64],
        config: TactileConfig,
        deflection_adr: NDArray[np.int64] | None = None,
    ) -> None:
        adr = np.asarray(force_adr, dtype=np.int64)
        if adr.shape != (FINGERS, TAXELS):
            raise ValueError(f"force_adr must have shape (2, 16), got {adr.shape}")
        self._idx = (adr[..., None] + np.arange(3)).reshape(-1)  # [96]
        self._deflection: NDArray[np.int64] | None = None
        if deflection_adr is not None:
            d = np.asarray(deflection_adr, dtype=np.int64)
            if d.shape != (FINGERS, TAXELS, 2):
                raise ValueError(f"deflection_adr must have shape (2, 16, 2), got {d.shape}")
            self._deflection = d.reshape(-1)
        self.config = config
        self._rng = np.random.default_rng(0)
        self._offset = np.zeros((FINGERS, FRAME_SIZE))
        self._sample = np.zeros((FINGERS, FRAME_SIZE))
        self._gain: NDArray[np.float64] | None = None  # [2, 1] per pad, with _drift
        self._drift = np.zeros((FINGERS, 1))

    def reset(self, seed: int | np.random.SeedSequence, drift: SensorDrift | None = None) -> None:
        """Draw a new per-trial offset and restart the noise stream from ``seed``; ``drift``:
        the trial's calibration error (None: none, the samples exactly as without it)."""
        self._rng = np.random.default_rng(seed)
        self._offset = self._rng.normal(0.0, self.config.offset_std, (FINGERS, FRAME_SIZE))
        self._sample = np.zeros((FINGERS, FRAME_SIZE))
        self._gain = None
        if drift is not None:
            self._gain = np.array(drift.gain)[:, None]
            self._drift = np.array(drift.drift)[:, None]

    def read_clean(
        self, sensordata: NDArray[np.float64], hand_rot: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """Noise-free frames, shape [2, 48], N (see module docstring for frames/signs).

        Args:
            sensordata: ``data.sensordata``.
            hand_rot: hand (TCP) rotation matrix, world ← hand, shape [3, 3].
        """
        f_world = sensordata[self._idx].reshape(FINGERS, TAXELS, 3)
        # Sensor = force by the taxel on the object (world axes); the pad feels the reaction.
        f_hand = -(f_world @ hand_rot)  # rows: hand-frame components of force on the pad
        if self._deflection is not None:
            # The Hall sensor reads the magnet's displacement: shear = mount stiffness ×
            # deflection (along hand x and z), the force with which the skin holds the object.
            k = self.config.pad.shear_stiffness
            d = sensordata[self._deflection].reshape(FINGERS, TAXELS, 2)
            f_hand[..., 0] = k * d[..., 0]
            f_hand[..., 2] = k * d[..., 1]
        out = np.empty((FINGERS, TAXELS, 3))
        # finger 0 (+y side): sensor z = +y_h, y = +z_h, x = -x_h
        out[0, :, 0] = -f_hand[0, :, 0]
        out[0, :, 1] = f_hand[0, :, 2]
        out[0, :, 2] = f_hand[0, :, 1]
        # finger 1 (−y side): sensor z = −y_h, y = +z_h, x = +x_h
        out[1, :, 0] = f_hand[1, :, 0]
        out[1, :, 1] = f_hand[1, :, 2]
        out[1, :, 2] = -f_hand[1, :, 1]
        return out.reshape(FINGERS, FRAME_SIZE)

    def take_sample(
        self, sensordata: NDArray[np.float64], hand_rot: NDArray[np.float64], time: float = 0.0
    ) -> None:
        """Sample the sensor now, ``time`` s after the trial's reset (noise included; the
        time only matters with a :class:`SensorDrift`); :meth:`read` returns the latest
        sample."""
        clean = self.read_clean(sensordata, hand_rot)
        if self._gain is not None:
            clean = self._gain * clean + self._drift * time
        noise = (
            self._rng.normal(0.0, self.config.noise_std, clean.shape)
            if (self.config.noise_std > 0.0)
            else 0.0
        )
        self._sample = clean + self._offset + noise

    def read(self) -> NDArray[np.float64]:
        """The latest sample's frames with offset and noise, shape [2, 48], N (a copy)."""
        return self._sample.copy()


def split_frame(frame: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Split [..., 48] frames into shear [..., 16, 2] and normal [..., 16] (views)."""
    f = np.asarray(frame)
    if f.shape[-1] != FRAME_SIZE:
        raise ValueError(f"a tactile frame has {FRAME_SIZE} values in its last axis, got {f.shape}")
    t = f.reshape(*f.shape[:-1], TAXELS, 3)
    return t[..., :2], t[..., 2]


def shear_features(frame: NDArray[np.float64]) -> NDArray[np.float64]:
    """Shear values of [..., 48] frames → [..., 32] (x, y per taxel), the classifier input."""
    shear, _ = split_frame(frame)
    return shear.reshape(*shear.shape[:-2], 2 * TAXELS)
