"""4 × 4 triaxial tactile pads (uSkin-like) made of sphere taxels and contact force sensors.

Layout
------
Each finger carries ``ROWS × COLS = 4 × 4`` sphere geoms of radius :data:`TAXEL_RADIUS`
on a square grid of pitch :data:`TAXEL_PITCH`, centred on the pad centre (which is the
hand's TCP height). Each taxel is read by a MuJoCo sensor
``<contact geom1="taxel" data="force" reduce="netforce"/>`` (force that the taxel exerts on
whatever it touches, world axes).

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

A shear value is the friction drag of the object on the skin: when the object slides
along ``+x`` of a pad, that pad's shear x grows positive, and it reverses with the
direction of slip. An in-hand rotation about the grip axis gives a shear pattern that
circulates about the pad centre.

Taxel order within a finger's 48 values: ``[taxel0.x, taxel0.y, taxel0.z, taxel1.x, …]``,
taxel ``k = row * 4 + col``; ``row`` runs along the sensor ``y`` (row 0 nearest the palm),
``col`` along the sensor ``x`` (col 0 at the most negative sensor ``x``).

Sensor effects (seeded): a per-trial constant offset per channel (σ ``offset_std``) and
white noise per sample (σ ``noise_std``), like the drift and noise of a real uSkin.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

ROWS = 4
COLS = 4
TAXELS = ROWS * COLS
#: values per finger frame: (shear x, shear y, normal z) × 16
FRAME_SIZE = 3 * TAXELS
TAXEL_RADIUS = 0.0025  # m
TAXEL_PITCH = 0.006  # m
FINGERS = 2


def taxel_grid() -> NDArray[np.float64]:
    """Taxel centres in sensor (x, y) pad coordinates, m, shape [16, 2]; order k = row*4 + col."""
    offs = (np.arange(COLS) - (COLS - 1) / 2.0) * TAXEL_PITCH
    rows = (np.arange(ROWS) - (ROWS - 1) / 2.0) * TAXEL_PITCH
    return np.array([(offs[c], rows[r]) for r in range(ROWS) for c in range(COLS)])


def taxel_name(finger: int, k: int) -> str:
    """Geom name of taxel ``k`` (0..15) on ``finger`` (0 = left/+y, 1 = right/−y)."""
    return f"taxel_f{finger}_{k:02d}"


@dataclass(frozen=True)
class TactileConfig:
    """Sensor-effect parameters.

    Attributes:
        noise_std: white noise σ per channel and sample, N.
        offset_std: σ of the per-trial constant offset per channel, N.
    """

    noise_std: float = 0.01
    offset_std: float = 0.02

    def __post_init__(self) -> None:
        for key in ("noise_std", "offset_std"):
            v = getattr(self, key)
            if not (isinstance(v, int | float) and np.isfinite(v) and v >= 0.0):
                raise ValueError(f"TactileConfig.{key} must be a finite number >= 0, got {v!r}")


class TactileReader:
    """Turns the 32 taxel contact sensors into two 48-value frames.

    Args:
        sensor_adr: start index in ``data.sensordata`` of each taxel sensor, shape
            [2, 16] (finger, taxel); each sensor has 3 values.
        config: noise/offset parameters.
    """

    def __init__(self, sensor_adr: NDArray[np.int64], config: TactileConfig) -> None:
        adr = np.asarray(sensor_adr, dtype=np.int64)
        if adr.shape != (FINGERS, TAXELS):
            raise ValueError(f"sensor_adr must have shape (2, 16), got {adr.shape}")
        self._idx = (adr[..., None] + np.arange(3)).reshape(-1)  # [96]
        self.config = config
        self._rng = np.random.default_rng(0)
        self._offset = np.zeros((FINGERS, FRAME_SIZE))

    def reset(self, seed: int | np.random.SeedSequence) -> None:
        """Draw a new per-trial offset and restart the noise stream from ``seed``."""
        self._rng = np.random.default_rng(seed)
        self._offset = self._rng.normal(0.0, self.config.offset_std, (FINGERS, FRAME_SIZE))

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

    def read(
        self, sensordata: NDArray[np.float64], hand_rot: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """Frames with offset and noise, shape [2, 48], N."""
        clean = self.read_clean(sensordata, hand_rot)
        noise = (
            self._rng.normal(0.0, self.config.noise_std, clean.shape)
            if (self.config.noise_std > 0.0)
            else 0.0
        )
        return clean + self._offset + noise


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
