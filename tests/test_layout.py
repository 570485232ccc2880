"""The layout's dependency rules (README "Layout"), read from every import in the package, lazy
imports inside functions included."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "rawfield"
LAYERS = ["isp", "capture", "calibration", "radiance", "sim", "workflows", "bench", "cli"]
"""Bottom to top: a package may import the ground modules and packages below it, never above."""


def _imports() -> dict[str, set[str]]:
    """Top-level package (or ground module) → the rawfield packages its modules import."""
    deps: dict[str, set[str]] = {}
    for f in PKG.rglob("*.py"):
        rel = f.relative_to(PKG).parts
        owner = rel[0].removesuffix(".py")
        for node in ast.walk(ast.parse(f.read_text())):
            names = []
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [node.module]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            for n in names:
                parts = n.split(".")
                if parts[0] == "rawfield" and len(parts) > 1 and parts[1] != owner:
                    deps.setdefault(owner, set()).add(parts[1])
    return deps


DEPS = _imports()


@pytest.mark.parametrize("low", ["isp", "capture", "radiance"])
def test_library_packages_never_import_workflows_sim_bench_or_cli(low):
    assert not DEPS.get(low, set()) & {"workflows", "sim", "bench", "cli"}, DEPS.get(low)


def test_isp_imports_no_capture_radiance_or_calibration():
    assert not DEPS.get("isp", set()) & {"capture", "radiance", "calibration"}, DEPS["isp"]


def test_every_package_imports_only_downwards():
    """The layers form a strict order, so there is no import cycle between packages."""
    for pkg, used in DEPS.items():
        if pkg == "__main__":  # python -m rawfield: the CLI's entry point, above everything
            assert used == {"cli"}, used
            continue
        if pkg not in LAYERS:  # ground modules (errors, metrics, imageio, ...) use nothing above isp
            assert used <= {"errors", "_fs", "_lazy", "isp"}, (pkg, used)
            continue
        above = set(LAYERS[LAYERS.index(pkg) + 1 :])
        assert not used & above, f"{pkg} imports {used & above}"
    assert "calibration" not in DEPS.get("radiance", set()) and "radiance" not in DEPS.get("calibration", set())


def test_every_error_class_lives_in_errors():
    for f in PKG.rglob("*.py"):
        if f.name == "errors.py":
            continue
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.ClassDef):
                bases = {b.id if isinstance(b, ast.Name) else getattr(b, "attr", "") for b in node.bases}
                assert not any(b.endswith("Error") for b in bases), f"{f}: class {node.name}"


def test_no_assert_validates_input():
    for f in PKG.rglob("*.py"):
        assert not any(isinstance(n, ast.Assert) for n in ast.walk(ast.parse(f.read_text()))), f


def test_build_training_is_the_only_constructor_of_a_trainer_outside_radiance():
    """Workflows, the bench, ``benchmarks/`` and the tests (but those of the Trainer itself, in tests/radiance/)
    train through :func:`rawfield.radiance.setup.build_training`, so the bench cannot drift from ``rawfield train``."""
    root = PKG.parent
    files = [*PKG.rglob("*.py"), *(root / "benchmarks").rglob("*.py"), *(root / "tests").rglob("*.py")]
    offenders = []
    for f in files:
        rel = f.relative_to(root).as_posix()
        if rel.startswith(("rawfield/radiance/", "tests/radiance/")) or rel == "tests/test_layout.py":
            continue
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.Call) and getattr(node.func, "id", getattr(node.func, "attr", None)) == "Trainer":
                offenders.append(f"{rel}:{node.lineno}")
    assert not offenders, offenders


def test_isp_modules_import_one_way_without_a_circle():
    """Inside ``isp``, every import (lazy ones too) between its modules forms no cycle: ``params`` and
    ``orientation`` below ``pipeline``, ``pipeline`` below ``process``."""
    graph: dict[str, set[str]] = {}
    for f in (PKG / "isp").glob("*.py"):
        mod = f.stem
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("rawfield.isp."):
                graph.setdefault(mod, set()).add(node.module.split(".")[2])
    seen: dict[str, int] = {}

    def visit(m: str, path: list[str]) -> None:
        if seen.get(m) == 1:
            raise AssertionError(f"import cycle in rawfield.isp: {' → '.join([*path, m])}")
        if seen.get(m) == 2:
            return
        seen[m] = 1
        for n in graph.get(m, ()):
            if n != m and (PKG / "isp" / f"{n}.py").is_file():
                visit(n, [*path, m])
        seen[m] = 2

    for m in list(graph):
        visit(m, [])
