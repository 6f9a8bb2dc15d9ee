"""Shared builders for the model tests (imported by name: pytest puts tests/ on sys.path)."""

from __future__ import annotations

import numpy as np

from slipmpc.models.normalisation import Normalisation


def random_normalisation(feature_index: list[int], seed: int) -> Normalisation:
    """Non-trivial normalisation statistics (centres, scales, feature standardisation)."""
    rng = np.random.default_rng(seed)
    return Normalisation(
        tactile_center=rng.normal(0, 2, 48).tolist(),
        tactile_scale=rng.uniform(0.5, 3, 48).tolist(),
        twist_mean=rng.normal(0, 0.1, 6).tolist(),
        twist_std=rng.uniform(0.05, 0.5, 6).tolist(),
        feature_index=list(feature_index),
        feature_mean=rng.normal(0, 1, len(feature_index)).tolist(),
        feature_std=rng.uniform(0.1, 2, len(feature_index)).tolist(),
    )
