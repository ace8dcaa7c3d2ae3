"""DEM templates: golden renderings, StrictUndefined, and `hmpnm render`."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from conftest import scene

from hmpnm.backends.dem import templates
from hmpnm.case import paper
from hmpnm.errors import BackendError

GOLDEN = Path(__file__).parent / "golden"


def _spec(n=2):
    return scene(n)[1]


STANDALONE = {
    "case_id": "S17",
    "script_name": "scene.py",
    "forces_file": "forces.csv",
    "forces_note": "golden-file forces",
    "positions_file": "positions.csv",
    "yade_py_dir": "/usr/lib/x86_64-linux-gnu/yade-double/py",
}


def _check_golden(name: str, text: str) -> None:
    path = GOLDEN / name
    if os.environ.get("HMPNM_UPDATE_GOLDEN") == "1":
        path.write_text(text)
    assert path.exists(), f"missing golden file {path} (HMPNM_UPDATE_GOLDEN=1 writes it)"
    assert text == path.read_text()


@pytest.mark.parametrize("mode", ["worker", "standalone"])
def test_yade_scene_matches_golden_file(mode):
    extra = STANDALONE if mode == "standalone" else {"case_id": "S17"}
    text = templates.render_yade(_spec(), mode, **extra)
    _check_golden(f"yade_scene_S17_n2_{mode}.py.golden", text)
    compile(text, "scene.py", "exec")  # it is valid Python


@pytest.mark.parametrize("mode", ["worker", "standalone"])
def test_liggghts_deck_and_data_match_golden_files(mode):
    extra = {"case_id": "S17"}
    if mode == "standalone":
        extra.update(
            deck_name="deck.in",
            forces_file="forces.in",
            forces_note="golden-file forces",
            positions_file="positions.dump",
            standalone_steps=20000,
        )
    files = templates.render_liggghts(_spec(), mode, **extra)
    _check_golden(f"liggghts_deck_S17_n2_{mode}.in.golden", files["deck"])
    _check_golden("liggghts_lattice_S17_n2.data.golden", files["data"])


def test_support_codes_follow_the_quarter_domain():
    codes = templates.support_codes(_spec(3))
    # rows bottom (J=0) to top (J=3): bottom row held, left column held,
    # top row y-rollers, right column x-rollers, corner held.
    assert codes == ["FFFF", "F..X", "F..X", "FYYF"]


def test_strict_undefined_names_the_missing_variable():
    ctx = templates.yade_context(_spec(), "standalone", case_id="x")  # no forces_file …
    with pytest.raises(BackendError, match=r"forces_note|forces_file|script_name"):
        templates.render("yade_scene.py.j2", **ctx)


def test_cli_render_writes_script_and_forces(cli, tmp_path):
    out = tmp_path / "in"
    res = cli("render", "S17", "--backend", "yade", "--out", str(out), "--event", "20")
    assert res.returncode == 0, res.stderr
    script = (out / "scene.py").read_text()
    assert "filling event 20" in script
    import numpy as np

    f = np.loadtxt(out / "forces.csv")
    assert f.shape == (51 * 51, 2) and np.abs(f).max() > 0
    compile(script, "scene.py", "exec")
    bad = cli("render", "S17", "--backend", "abaqus", "--out", str(tmp_path / "x"))
    assert bad.returncode == 2 and "abaqus" in bad.stderr


@pytest.mark.requires_yade
def test_rendered_standalone_scene_runs_under_debian_python(tmp_path):
    import subprocess

    import numpy as np

    import hmpnm

    paths = hmpnm.render(paper("S17").replace(**{"network.n": 6}), "yade", tmp_path, event=5)
    res = subprocess.run(
        ["/usr/bin/python3", str(paths["script"])],
        capture_output=True,
        text=True,
        timeout=300,
        env=dict(os.environ, HOME=str(tmp_path)),
    )
    assert res.returncode == 0, res.stderr[-2000:]
    x = np.loadtxt(tmp_path / "positions.csv")
    assert x.shape == (49, 2) and np.all(np.isfinite(x))
