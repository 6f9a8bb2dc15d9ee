"""Finding the ONNX Runtime shared library that the ``onnxruntime`` wheel ships.

The Rust core does not link ONNX Runtime; it opens this file at run time (``ort``'s
``load-dynamic``), so the Python wheel is the only copy of the runtime on the machine.
"""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path

from slipmpc._core import OnnxRuntimeError

ENV_VAR = "SLIPMPC_ORT_LIBRARY"
"""Environment variable that overrides the library path."""


def onnxruntime_library() -> Path:
    """Path of ``libonnxruntime.so.*`` in the installed ``onnxruntime`` package.

    ``$SLIPMPC_ORT_LIBRARY``, when set, wins.

    Raises:
        OnnxRuntimeError: onnxruntime is not installed or ships no shared library.
    """
    override = os.environ.get(ENV_VAR)
    if override:
        path = Path(override)
        if not path.is_file():
            raise OnnxRuntimeError(f"${ENV_VAR} is {override!r}, which is not a file")
        return path
    spec = importlib.util.find_spec("onnxruntime")
    if spec is None or not spec.submodule_search_locations:
        raise OnnxRuntimeError(
            "the onnxruntime package is not installed; `pip install 'onnxruntime>=1.23'`"
        )
    for root in spec.submodule_search_locations:
        capi = Path(root) / "capi"
        found = sorted(capi.glob("libonnxruntime.so*")) + sorted(capi.glob("onnxruntime.dll"))
        found += sorted(capi.glob("libonnxruntime*.dylib"))
        # Prefer the fully versioned file (libonnxruntime.so.1.32.0) over symlinks.
        if found:
            return max(found, key=lambda p: (len(p.name), p.name))
    raise OnnxRuntimeError(
        f"no libonnxruntime shared library under {list(spec.submodule_search_locations)}; "
        "reinstall onnxruntime (≥ 1.23) from PyPI"
    )
