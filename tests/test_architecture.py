"""The layering rules of docs/architecture.md, checked on the source's imports."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest
from conftest import ROOT

PKG = ROOT / "hmpnm"

LOW = [
    "physics",
    "network",
    "flow",
    "case",
    "cases",
    "dimensionless",
    "linsolve",
    "units",
    "io",
    "errors",
]
HIGH = {
    "coupling",
    "api",
    "cli",
    "sweep",
    "reproduce",
    "speed_accuracy",
    "fidelity",
    "outputs",
    "figures",
}
PLOTTING = {"matplotlib", "pyvista"}
WORKERS = [
    "backends/yade_worker.py",
    "backends/liggghts_worker.py",
    "backends/_worker_io.py",
    "backends/_frames.py",
]


def imports_of(relpath: str) -> set[str]:
    """Dotted names a module imports (module level or lazy), relative ones as ``hmpnm.…``."""
    path = PKG / relpath
    package = ["hmpnm", *Path(relpath).parent.parts]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = package[: len(package) - node.level + 1] if node.level else []
            module = ".".join([*base, *(node.module.split(".") if node.module else [])])
            found.add(module)
            found.update(f"{module}.{alias.name}" for alias in node.names)
    return found


def test_architecture_low_layers_import_nothing_above():
    for name in LOW:
        imported = imports_of(f"{name}.py")
        bad = {m for m in imported if m.split(".")[0] in PLOTTING}
        bad |= {m for m in imported if m.startswith("hmpnm.backends")}
        bad |= {m for m in imported if m.split(".")[:2][-1] in HIGH and m.startswith("hmpnm.")}
        assert not bad, f"{name}.py imports {sorted(bad)}"


@pytest.mark.parametrize("path", sorted(p.name for p in (PKG / "backends").glob("*.py")))
def test_architecture_backends_do_not_import_flow_or_loop(path):
    imported = imports_of(f"backends/{path}")
    forbidden = {"hmpnm.flow", "hmpnm.network", "hmpnm.coupling", "hmpnm.api", "hmpnm.cli"}
    assert not {
        m for m in imported if m.split(".")[0:2] and ".".join(m.split(".")[:2]) in forbidden
    }


def test_architecture_coupling_knows_only_the_protocol():
    imported = imports_of("coupling.py")
    concrete = {
        m
        for m in imported
        if m.startswith("hmpnm.backends") and not m.startswith("hmpnm.backends.base")
    }
    assert not concrete, concrete
    source = (PKG / "coupling.py").read_text()
    assert ".name ==" not in source and ".name !=" not in source and ".name in" not in source


@pytest.mark.parametrize("path", WORKERS)
def test_architecture_dem_workers_need_no_hmpnm(path):
    # They run under another interpreter (Debian's python3 for YADE) without hmpnm installed.
    imported = imports_of(path)
    assert not {m for m in imported if m.startswith("hmpnm")}, path


def test_architecture_cli_imports_only_public_entry_points():
    imported = {m for m in imports_of("cli.py") if m.startswith("hmpnm.")}
    modules = {".".join(m.split(".")[:2]) for m in imported}
    allowed = {
        "hmpnm.api",
        "hmpnm.cases",
        "hmpnm.errors",
        "hmpnm.sweep",
        "hmpnm.reproduce",
        "hmpnm.speed_accuracy",
        "hmpnm.figures",
        "hmpnm.dimensionless",
        "hmpnm.io",
        "hmpnm.__version__",
    }
    assert modules <= allowed, sorted(modules - allowed)
    for numeric in ("hmpnm.flow", "hmpnm.coupling", "hmpnm.physics", "hmpnm.backends"):
        assert numeric not in modules


def test_architecture_imports_resolve_relative_names():
    # Guard for the checker itself: it must see coupling's relative import of the protocol.
    assert "hmpnm.backends.base" in imports_of("coupling.py")
    assert "hmpnm.physics" in imports_of("backends/spring.py")
    assert "hmpnm.coupling" in imports_of("api.py")
    assert "hmpnm.backends.spring" in imports_of("api.py")  # a lazy import inside a function
