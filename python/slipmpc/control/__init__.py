"""Controllers: the proactive trajectory-modulation controller (Rust core)."""

from .proactive import ProactiveController, default_models_dir, model_files
from .runtime_library import onnxruntime_library

__all__ = ["ProactiveController", "default_models_dir", "model_files", "onnxruntime_library"]
