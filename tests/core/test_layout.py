"""The architecture of docs/architecture.md, checked: the import contracts hold, the kernel
stays small, its functions short, and ``import ns1002_core`` loads no room."""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
CORE = ROOT / "ns1002_core"
# Issue 11 asks for under 3.5 k lines (docs/architecture.md tells how it got there). What a
# change adds to the kernel it must take out elsewhere.
KERNEL_MAX_LINES = 3500
FUNCTION_MAX_LINES = 80   # issue 11: "no function over 80 lines in the kernel"


def _contracts() -> list[dict]:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"][
        "contracts"]


def kernel_modules() -> list[Path]:
    """The files of the kernel layer of the layers contract (the one with ':' siblings)."""
    layers = next(c for c in _contracts() if c["type"] == "layers")["layers"]
    kernel = next(layer for layer in layers
                  if "pipeline" in [name.strip() for name in layer.split(":")])
    return [CORE / f"{name.strip()}.py" for name in kernel.split(":")] + [CORE / "__init__.py"]


def test_import_contracts_hold_and_none_is_ignored():
    exe = shutil.which("lint-imports", path=str(Path(sys.executable).parent))
    if exe is None:
        pytest.fail("lint-imports is missing: pip install -e '.[test]' (import-linter)")
    assert not any("ignore_imports" in c for c in _contracts())
    out = subprocess.run([exe], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stdout[-3000:]
    assert "0 broken" in out.stdout


def test_every_kernel_module_exists_and_the_kernel_is_small():
    files = kernel_modules()
    missing = [f.name for f in files if not f.exists()]
    assert not missing, f"listed in the layers contract but absent: {missing}"
    lines = sum(len(f.read_text().splitlines()) for f in files)
    assert lines < KERNEL_MAX_LINES, f"the kernel has {lines} lines"


def test_no_kernel_function_is_longer_than_80_lines():
    long = []
    for f in [*kernel_modules(), CORE / "testing.py"]:
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                n = node.end_lineno - node.lineno + 1
                if n > FUNCTION_MAX_LINES:
                    long.append(f"{f.name}:{node.lineno} {node.name} ({n} lines)")
    assert not long, "split these: " + ", ".join(long)


def test_import_ns1002_core_loads_no_room_and_no_plugin():
    code = ("import sys, ns1002_core\n"
            "print([m for m in sys.modules if m.startswith(('ns1002_core.sim', "
            "'ns1002_core.live', 'ns1002_core.study', 'ns1002_core.tools', 'ns1002_plugins', "
            "'serial', 'matplotlib'))])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "[]"
