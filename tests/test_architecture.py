"""The shape of the code (docs/architecture.md): its import contracts, no import
cycles, the DEM workers' standalone imports, and the backend registry."""

from __future__ import annotations

import ast
import os
import sys
import textwrap
from pathlib import Path

import grimp
import pytest
from conftest import ROOT

import hmpnm
from hmpnm import backends
from hmpnm.case import paper
from hmpnm.errors import CaseError

PKG = ROOT / "hmpnm"
WORKERS = ["yade_worker.py", "liggghts_worker.py", "_worker_io.py", "_frames.py"]


def test_architecture_import_contracts_hold(monkeypatch, capsys):
    """Every import-linter contract of pyproject.toml (layers and the nevers)."""
    from importlinter.cli import lint_imports

    monkeypatch.chdir(ROOT)
    code = lint_imports(no_cache=True, no_logo=True)
    out = capsys.readouterr().out
    assert code == 0, out[-4000:]
    assert "6 kept, 0 broken" in out


def _cycles(graph: grimp.ImportGraph) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in graph.find_modules_directly_imported_by(v):
            if not w.startswith("hmpnm"):
                continue
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    sys.setrecursionlimit(max(10_000, sys.getrecursionlimit()))
    for m in sorted(graph.modules):
        if m.startswith("hmpnm") and m not in index:
            visit(m)
    return found


def test_architecture_no_import_cycles_counting_lazy_imports():
    graph = grimp.build_graph("hmpnm")
    assert _cycles(graph) == []
    # The checker sees imports inside functions: run's lazy import of the writers.
    assert "hmpnm.io.outputs" in graph.find_modules_directly_imported_by("hmpnm.jobs.run")


def test_architecture_cycle_checker_finds_a_cycle():
    graph = grimp.ImportGraph()
    for m in ("hmpnm.a", "hmpnm.b", "hmpnm.c"):
        graph.add_module(m)
    graph.add_import(importer="hmpnm.a", imported="hmpnm.b")
    graph.add_import(importer="hmpnm.b", imported="hmpnm.a")
    graph.add_import(importer="hmpnm.b", imported="hmpnm.c")
    assert _cycles(graph) == [["hmpnm.a", "hmpnm.b"]]


def _top_imports(path: Path) -> set[str]:
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            found.add("." if node.level else node.module.split(".")[0])
    return found


@pytest.mark.parametrize("name", WORKERS)
def test_architecture_dem_workers_need_no_hmpnm(name):
    # They run under another interpreter (Debian's python3 for YADE) without hmpnm:
    # only the standard library, numpy, scipy, the engine and their sibling files.
    imported = _top_imports(PKG / "backends" / "dem" / name)
    assert "hmpnm" not in imported and "." not in imported, (name, sorted(imported))


def test_architecture_coupling_never_tests_a_backend_name():
    files = sorted((PKG / "coupling").glob("*.py"))
    assert {f.name for f in files} >= {"loop.py", "policy.py", "rules.py", "outcome.py"}
    for f in files:
        source = f.read_text()
        for needle in (".name ==", ".name !=", ".name in"):
            assert needle not in source, f.name


def test_architecture_oracles_live_in_hmpnm_testing():
    from hmpnm import testing

    assert testing.ReferenceDrainage.__module__ == "hmpnm.testing.drainage"
    assert testing.solve_chains_reference.__module__ == "hmpnm.testing.springs"
    from hmpnm.backends import spring

    assert not hasattr(spring, "solve_chains_reference")


def test_architecture_no_module_over_500_lines_unless_named():
    allowed: set[str] = set()
    long = {
        p.relative_to(PKG).as_posix(): len(p.read_text().splitlines())
        for p in PKG.rglob("*.py")
        if len(p.read_text().splitlines()) > 500
    }
    assert set(long) <= allowed, long


# ---------------------------------------------------------------------------------
# the registry and its entry points
# ---------------------------------------------------------------------------------
DUMMY = '''
from hmpnm.backends.rigid import RigidBackend


class DummyBackend(RigidBackend):
    """A backend another package adds: the rigid one under another name."""

    name = "dummy"
'''


def _fake_distribution(root: Path) -> None:
    """An installed distribution 'hmpnm-dummy' (module + .dist-info with an entry
    point in the hmpnm.backends group), as pip would leave it in site-packages."""
    (root / "hmpnm_dummy_backend.py").write_text(textwrap.dedent(DUMMY))
    info = root / "hmpnm_dummy-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: hmpnm-dummy\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(
        f"[{backends.ENTRY_POINT_GROUP}]\ndummy = hmpnm_dummy_backend:DummyBackend\n"
    )


def test_registry_finds_a_backend_from_a_fake_distribution(tmp_path, monkeypatch):
    assert "dummy" not in backends.names()
    _fake_distribution(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    assert backends.names()[:5] == ["rigid", "spring", "contact", "yade", "liggghts"]
    assert "dummy" in backends.names()
    cls = backends.get("dummy")
    assert cls.__name__ == "DummyBackend" and cls.available()
    # Case validation asks the registry too, and a run goes through it.
    case = paper("S17").replace(**{"network.n": 6, "run.backend": "dummy"})
    result = hmpnm.run(case)
    assert result.summary["backend"] == "dummy"
    assert result.summary["max_displacement_m"] == 0.0


def test_registry_scans_entry_points_once_until_a_package_is_installed(tmp_path, monkeypatch):
    from hmpnm import registry

    calls = []
    real = registry.entry_points
    monkeypatch.setattr(registry, "entry_points", lambda **kw: calls.append(kw) or real(**kw))
    monkeypatch.syspath_prepend(str(tmp_path))  # a folder on the path before the install
    for _ in range(5):
        assert "dummy" not in registry.backend_names()
        registry.load_backend("rigid")
    assert len(calls) == 1
    _fake_distribution(tmp_path)  # installed into that folder: its mtime changes
    # (on a file system whose timestamps are coarse the write may not have ticked it)
    os.utime(tmp_path, ns=(0, os.stat(tmp_path).st_mtime_ns + 1))
    assert "dummy" in registry.backend_names()
    assert len(calls) == 2


def test_registry_unknown_backend_is_refused_by_case_validation():
    with pytest.raises(CaseError, match=r"RunSettings\.backend") as info:
        paper("S17").replace(**{"run.backend": "abaqus"})
    assert "'spring'" in str(info.value)
