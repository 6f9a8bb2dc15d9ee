"""What an exported or imported graph is held to: on random inputs over the training range,
ONNX Runtime's outputs agree with torch's within :data:`PARITY_TOL`."""

from __future__ import annotations

import numpy as np

from .actp import ACTP

PARITY_TOL = 1e-4
"""Maximum absolute difference allowed between torch and onnxruntime outputs."""


def example_inputs(actp: ACTP, batch: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Random raw-unit inputs spread over ±1.5 x the training range of each channel."""
    cfg = actp.config
    c, s = actp.tactile_center.numpy(), actp.tactile_scale.numpy()
    m, d = actp.twist_mean.numpy(), actp.twist_std.numpy()
    return {
        "tactile_context": (
            c + s * rng.uniform(-1.5, 1.5, (batch, cfg.context, cfg.tactile_dim))
        ).astype(np.float32),
        "robot_context": (m + d * rng.normal(size=(batch, cfg.context, cfg.twist_dim))).astype(
            np.float32
        ),
        "actions": (m + d * rng.normal(size=(batch, cfg.horizon, cfg.twist_dim))).astype(
            np.float32
        ),
    }


__all__ = ["PARITY_TOL", "example_inputs"]
