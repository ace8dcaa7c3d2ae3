"""`hmpnm run`: the command, its files (JSON, CSV, NPZ, VTK series, PNG)."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from conftest import assert_png_not_blank

import hmpnm
from hmpnm.case import paper


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "S17n16"
    case = paper("S17").replace(**{"network.n": 16, "case_id": "S17n16"})
    result = hmpnm.run(case, out=out, save_every=20)
    return result, out


@pytest.mark.parametrize(("case_id", "deformed"), [("S17", True), ("S48", False)])
def test_cli_run_paper_case_finishes_and_reports(cli, tmp_path, case_id, deformed):
    """`hmpnm run S17|S48 --backend spring`: the paper reports S17 deformed, S48 not."""
    out = tmp_path / case_id
    res = cli("run", case_id, "--backend", "spring", "--out", str(out), "--quiet")
    assert res.returncode == 0, res.stderr
    assert f"outputs: {out.resolve()}" in res.stdout
    s = json.loads((out / "summary.json").read_text())
    assert s["breakthrough"] is True
    assert s["deformed"] is deformed
    assert s["backend"] == "spring" and s["events"] > 1000
    for name in ("invasion.png", "displacement.png", "history.png"):
        assert_png_not_blank(out / "figures" / name)


def test_summary_has_every_field(small_run):
    _result, out = small_run
    s = json.loads((out / "summary.json").read_text())
    for key in (
        "inputs",
        "dimensionless",
        "saturation_at_breakthrough",
        "P_max_Pa",
        "P_max_over_E",
        "max_displacement_m",
        "deformed",
        "fractured",
        "events",
        "coupling_steps",
        "solver",
        "wall_time_s",
        "hmpnm_version",
        "input_hash",
    ):
        assert key in s, key
    assert s["wall_time_s"]["flow"] > 0 and s["wall_time_s"]["mechanics"] > 0
    assert 0 < s["saturation_at_breakthrough"] <= 1
    assert s["dimensionless"]["tau1"] > 0  # permeability came from the flow solve
    assert s["inputs"]["grains"]["effective_modulus_Pa"] == 5e5


def test_history_csv_is_one_row_per_event(small_run):
    result, out = small_run
    h = pd.read_csv(out / "history.csv")
    assert len(h) == result.summary["events"]
    assert h["event"].tolist() == list(range(1, len(h) + 1))
    assert (np.diff(h["time_s"]) >= 0).all()
    # the default backend, contact, first solves at event 25 (its interval, halved
    # where a step moved a throat radius too far) and last at breakthrough
    s = result.summary
    assert s["backend"] == "contact" and s["coupling"]["every_events"] == 25
    coupled = h.loc[h["coupled"], "event"].tolist()
    assert coupled[0] == 25 and coupled[-1] == len(h)
    assert len(coupled) == s["coupling_steps"] < len(h)
    assert h["max_displacement_m"].max() == pytest.approx(result.summary["max_displacement_m"])


def test_fields_npz_holds_final_state(small_run):
    result, out = small_run
    f = np.load(out / "fields.npz")
    n = 16
    assert f["pore_pressure_Pa"].shape == (n * n,)
    assert f["grain_positions_m"].shape == ((n + 1) ** 2, 2)
    u = np.hypot(*f["grain_displacement_m"].T)
    assert u.max() <= result.summary["max_displacement_m"] + 1e-15
    assert set(np.unique(f["pore_status"])) <= {0, 1, 2, 3}


def test_vtk_series_reads_back_with_pyvista(small_run):
    pv = pytest.importorskip("pyvista")
    result, out = small_run
    reader = pv.get_reader(out / "vtk" / "run.pvd")
    times = reader.time_values
    assert len(times) >= 3 and times[0] == 0.0
    assert times == sorted(times)
    reader.set_active_time_value(times[-1])
    mesh = reader.read()[0]
    n_p = 16 * 16
    for name in ("pressure_Pa", "saturation", "status", "displacement_m", "kind"):
        assert name in mesh.point_data, name
    assert "throat_radius_m" in mesh.cell_data
    f = np.load(out / "fields.npz")
    assert np.allclose(mesh.point_data["pressure_Pa"][:n_p], f["pore_pressure_Pa"], rtol=1e-12)
    disp = mesh.point_data["displacement_m"][n_p:, :2]
    assert np.allclose(disp, f["grain_displacement_m"], rtol=1e-12, atol=1e-18)
    lines = mesh.lines.reshape(-1, 3)
    assert lines.shape[0] == result.network.n_throats
    # every .vtp of the series is a valid file too
    for vtp in sorted((out / "vtk").glob("*.vtp"))[:3]:
        assert pv.read(vtp).n_points == n_p + 17 * 17


def test_figures_are_not_blank(small_run):
    _, out = small_run
    for name in ("invasion.png", "displacement.png", "history.png"):
        assert_png_not_blank(out / "figures" / name)


def test_failed_write_leaves_no_half_output(tmp_path, monkeypatch):
    from hmpnm.io import figures

    case = paper("S17").replace(**{"network.n": 6})
    result = hmpnm.run(case)

    def boom(*a, **k):
        raise RuntimeError("disk full")

    monkeypatch.setattr(figures, "run_figures", boom)
    with pytest.raises(RuntimeError):
        result.write(tmp_path / "out")
    assert list(tmp_path.iterdir()) == []


def test_cli_run_bad_case_file_exits_2(cli, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(paper("S17").replace(case_id="x").to_dict().__repr__())
    res = cli("run", str(bad), "--out", str(tmp_path / "o"))
    assert res.returncode == 2
    assert len(res.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()
