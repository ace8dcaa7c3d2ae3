"""The compiled kernels' on-disk cache goes stale with any file their module imports
from its package (hmpnm.flow._jit), not only with the kernel's own file."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from hmpnm.flow import _jit

ROOT = Path(__file__).resolve().parents[1]
FLOW = ROOT / "hmpnm" / "flow"

# Two packages of a caller and its callee in another file: one with hmpnm's kernel
# decorator, one with numba's own cache=True (the control: it keeps the stale code).
DECORATORS = {
    "ours": ("from hmpnm.flow._jit import kernel", "@kernel"),
    "numbas": ("from numba import njit", "@njit(cache=True)"),
}
CALLEE = "{imp}\n\n\n{deco}\ndef bump(x):\n    return x + {k}\n"
CALLER = "{imp}\n\nfrom .callee import bump\n\n\n{deco}\ndef twice(x):\n    return 2 * bump(x)\n"
PROBE = """
from ours.caller import twice
from numbas.caller import twice as control
print(twice(1), control(1), sum(twice.stats.cache_hits.values()))
"""


def _write(tmp_path: Path, k: int) -> None:
    for pkg, (imp, deco) in DECORATORS.items():
        d = tmp_path / pkg
        d.mkdir(exist_ok=True)
        (d / "__init__.py").write_text("")
        (d / "callee.py").write_text(CALLEE.format(imp=imp, deco=deco, k=k))
        (d / "caller.py").write_text(CALLER.format(imp=imp, deco=deco))


def _probe(tmp_path: Path) -> list[int]:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba")}
    env["PYTHONPATH"] = os.pathsep.join([str(tmp_path), str(ROOT), env.get("PYTHONPATH", "")])
    proc = subprocess.run(
        [sys.executable, "-c", PROBE], env=env, capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr
    return [int(w) for w in proc.stdout.split()]


def test_a_callers_cache_is_stale_when_only_its_callees_file_changes(tmp_path):
    """Compile and cache twice(x) = 2 (x + 1); change only the callee's file to x + 2
    (same size): our caller runs the new code; numba's own cache loads the old one.
    Unchanged, our caller is loaded from the cache (a hit), not compiled again."""
    _write(tmp_path, 1)
    assert _probe(tmp_path) == [4, 4, 0]
    _write(tmp_path, 2)
    assert _probe(tmp_path) == [6, 4, 0]  # numba's: 2 (1 + 1), stale
    assert _probe(tmp_path) == [6, 4, 1]


def test_the_steps_stamp_covers_every_file_of_the_core():
    """The step's cache stamp covers each file whose kernels it calls (directly or
    through its callees), and a leaf kernel's stamp none of the core's."""
    from hmpnm.flow import _ip, _step

    core = {"_layout", "_woodbury", "_factor", "_interval", "_invade", "_step"}
    leaves = {"_cholesky", "_supernodal", "_jit"}
    assert {f.stem for f in _jit.sources(_step.__file__)} == core | leaves
    assert {f.stem for f in _jit.sources(_ip.__file__)} == {"_ip", "_jit"}
    stamp = _step.step._cache._impl.locator.get_source_stamp()
    assert stamp[1] == _jit.source_stamp(_step.__file__)


def test_every_kernel_of_the_flow_package_uses_the_covering_cache():
    for path in FLOW.glob("*.py"):
        assert "njit(" not in path.read_text() or path.name == "_jit.py", path.name
