"""The package's layers read one way: training → model files ← controllers ← evaluation → CLI.

The controllers run on a real arm without the simulator or torch; the simulation and the
training never reach into the controllers; each contract lives in the lowest layer that needs
it (:mod:`slipmpc.contract`, :mod:`slipmpc.model_files`).
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

import slipmpc

PACKAGE = Path(slipmpc.__file__).resolve().parent

# For each part of the package, the parts it must never import (directly, at any depth).
FORBIDDEN: dict[str, set[str]] = {
    "contract": {"sim", "data", "models", "control", "eval", "cli", "model_files"},
    "model_files": {"sim", "data", "models", "control", "eval", "cli"},
    "control": {"sim", "data", "models", "eval", "cli"},
    "sim": {"data", "models", "control", "eval", "cli"},
    "data": {"models", "control", "eval", "cli"},
    "models": {"control", "eval", "cli"},
    "eval": {"models", "cli"},
    "gym": {"data", "models", "cli"},
    "video": {"data", "models", "eval", "cli"},
    "robot": {"models", "gym", "cli"},
    "sweep": {"sim", "data", "models", "control", "eval", "robot", "gym", "video", "cli"},
    "arguments": {"sim", "data", "models", "control", "eval", "robot", "gym", "video", "cli"},
    "values": {"sim", "data", "models", "control", "eval", "robot", "gym", "video", "cli"},
}


def _part(path: Path) -> str:
    rel = path.relative_to(PACKAGE)
    return rel.parts[0].removesuffix(".py")


def _imported_parts(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out: set[str] = set()
    for node in ast.walk(tree):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: within the same part
                continue
            names = [node.module or ""]
            if node.module == "slipmpc":
                names += [f"slipmpc.{a.name}" for a in node.names]
        for name in names:
            parts = name.split(".")
            if parts[0] == "slipmpc" and len(parts) > 1:
                out.add(parts[1])
    return out


def test_no_part_imports_a_layer_above_it() -> None:
    violations = []
    for path in sorted(PACKAGE.rglob("*.py")):
        part = _part(path)
        bad = _imported_parts(path) & FORBIDDEN.get(part, set())
        if bad:
            violations.append(f"{path.relative_to(PACKAGE)} imports {sorted(bad)}")
    assert not violations, "\n".join(violations)


@pytest.mark.parametrize("module", ["slipmpc", "slipmpc.control", "slipmpc.control.factory"])
def test_the_controllers_load_without_the_simulator_or_torch(module: str) -> None:
    code = (
        f"import sys, {module}; "
        "loaded = [m for m in ('mujoco', 'torch', 'slipmpc.sim', 'slipmpc.models') "
        "if m in sys.modules]; "
        "assert not loaded, loaded"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


def test_shared_constants_come_from_the_compiled_core() -> None:
    from slipmpc import _core, contract, model_files
    from slipmpc.control import interface

    assert (contract.CONTEXT, contract.HORIZON) == (_core.CONTEXT, _core.HORIZON) == (10, 10)
    assert (contract.TACTILE_DIM, contract.TWIST_DIM) == (48, 6)
    assert model_files.STATE_NAMES is _core.STATE_NAMES
    assert interface.Observation is contract.Observation
    # The default optimisation horizon is the models' horizon.
    assert slipmpc.OptimiserConfig().horizon == contract.HORIZON
