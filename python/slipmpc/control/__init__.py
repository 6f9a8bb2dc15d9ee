"""Controllers: proactive and reactive trajectory modulation (Rust core)."""

from .proactive import (
    ProactiveController,
    ReactiveTrajectoryController,
    default_models_dir,
    model_files,
)
from .runtime_library import onnxruntime_library

__all__ = [
    "ProactiveController",
    "ReactiveTrajectoryController",
    "default_models_dir",
    "model_files",
    "onnxruntime_library",
]
