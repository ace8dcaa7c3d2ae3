"""Following the grains in a run (issue 22): the case keys [run] rebuild and
rebuild_strain, what summary.json says of the rebuilds, and the outputs (fields.npz,
figures, the VTK series) on the networks the run was on."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from conftest import assert_png_not_blank

from hmpnm.case import paper
from hmpnm.errors import CaseError

#: S17 on a random pack of 121 grains on contact: its grains change the
#: triangulation by themselves (2 rebuilds measured); the strain threshold adds one
#: at the first solve, so the test does not hang on one grain's path.
SETS = (
    "--set", "network.pack=random", "--set", "network.n=10",
    "--set", "run.rebuild=triangulation", "--set", "run.rebuild_strain=0.01",
)  # fmt: skip


def _case():
    return paper("S17").replace(
        **{
            "network.pack": "random",
            "network.n": 10,
            "run.backend": "contact",
            "run.rebuild": "triangulation",
            "run.rebuild_strain": 0.01,
        }
    )


@pytest.fixture(scope="module")
def rebuilt_run(tmp_path_factory):
    from conftest import run_cli

    out = tmp_path_factory.mktemp("rebuild") / "S17r"
    res = run_cli("run", "S17", "--backend", "contact", *SETS, "--out", str(out), "--quiet")
    assert res.returncode == 0, res.stderr
    return out


def test_summary_counts_the_rebuilds_and_the_grain_travel(rebuilt_run):
    """`hmpnm run S17 --set run.rebuild=triangulation` on a random pack: summary.json
    counts the rebuilds (> 0), names each one's event and reason, and the largest
    grain travel is that of fields.npz's displacements."""
    s = json.loads((rebuilt_run / "summary.json").read_text())
    rb = s["rebuild"]
    assert s["inputs"]["run"]["rebuild"] == "triangulation" and rb["mode"] == "triangulation"
    assert rb["strain"] == 0.01
    assert rb["count"] == len(rb["rebuilds"]) > 0
    events = [r["event"] for r in rb["rebuilds"]]
    assert events == sorted(set(events)) and 0 < events[0] <= s["events"]
    assert {r["reason"] for r in rb["rebuilds"]} <= {"triangulation", "strain"}
    f = np.load(rebuilt_run / "fields.npz")
    travel = np.hypot(*f["grain_displacement_m"].T)
    assert rb["max_grain_travel_m"] == pytest.approx(travel.max(), rel=1e-12)
    d = 2.0 * f["grain_radius_m"]
    assert rb["max_grain_travel_over_diameter"] == pytest.approx((travel / d).max(), rel=1e-12)
    assert rb["final_pores"] == rb["rebuilds"][-1]["pores"]
    assert rb["final_throats"] == rb["rebuilds"][-1]["throats"]


def test_invaded_volume_is_q_t_on_the_final_network(rebuilt_run):
    """fields.npz is on the final network (its pore and throat counts), and Σ S·V over
    its pores less the initial inlet pore's volume is Q·t within 1e-9."""
    from hmpnm.network import from_case

    s = json.loads((rebuilt_run / "summary.json").read_text())
    f = np.load(rebuilt_run / "fields.npz")
    rb = s["rebuild"]
    assert f["pore_saturation"].size == f["pore_volume_m3"].size == rb["final_pores"]
    assert f["throat_conns"].shape == (rb["final_throats"], 2)
    assert f["cell_indptr"].size == rb["final_pores"] + 1
    first = from_case(_case())
    assert first.n_particles == f["grain_radius_m"].size
    q = s["inputs"]["injection"]["rate_m3_per_s"]
    inj = q * s["time_s"]
    assert s["injected_volume_m3"] == pytest.approx(inj, rel=1e-12)
    invaded = float((f["pore_saturation"] * f["pore_volume_m3"]).sum())
    v0 = first.pore_volume[first.inlet]
    assert abs(invaded - v0 - inj) <= 1e-9 * inj
    for name in ("invasion.png", "displacement.png", "history.png"):
        assert_png_not_blank(rebuilt_run / "figures" / name)


def test_vtk_series_draws_each_snapshot_on_its_network(rebuilt_run):
    """Every .vtp parses; a snapshot's rebuild_count is the number of rebuilds at or
    before its event; the first one after a rebuild has that rebuild's pore and throat
    counts, after one on a changed triangulation other polygons than the step before
    and throats marked opened (throat_new); the last one is fields.npz's network."""
    pv = pytest.importorskip("pyvista")
    s = json.loads((rebuilt_run / "summary.json").read_text())
    rebuilds = s["rebuild"]["rebuilds"]
    f = np.load(rebuilt_run / "fields.npz")
    n_q = f["grain_radius_m"].size
    pvd = (rebuilt_run / "vtk" / "run.pvd").read_text()
    names = re.findall(r'file="([^"]+)"', pvd)
    assert len(names) > len(rebuilds)
    meshes = []
    for name in names:
        mesh = pv.read(rebuilt_run / "vtk" / name)
        event = int(name.split("_event_")[1].split(".")[0])
        count = int(mesh.cell_data["rebuild_count"][0])
        assert (mesh.cell_data["rebuild_count"] == count).all()
        assert count == sum(r["event"] <= event for r in rebuilds)
        n_p = int((mesh.point_data["kind"] == 0).sum())
        assert mesh.n_points == n_p + n_q
        assert _polygons(mesh.faces) == n_p
        meshes.append((event, count, n_p, mesh))
    first = meshes[0][3]
    assert int(first.cell_data["throat_new"].max()) == 0
    after = next(m for m in meshes if m[1] == 1)
    assert after[2] == rebuilds[0]["pores"] and after[3].n_lines == rebuilds[0]["throats"]
    # the first rebuild on a changed triangulation: new polygons, throats opened
    k = next(i for i, r in enumerate(rebuilds) if r["reason"] == "triangulation")
    before = [m for m in meshes if m[1] == k][-1][3]
    after = next(m for m in meshes if m[1] == k + 1)
    assert after[2] == rebuilds[k]["pores"] and after[3].n_lines == rebuilds[k]["throats"]
    assert not np.array_equal(after[3].faces, before.faces)
    opened = after[3].cell_data["throat_new"]
    assert int((opened == 1).sum()) > 0 and int((opened >= 0).sum()) == rebuilds[k]["throats"]
    last = meshes[-1][3]
    assert meshes[-1][1] == len(rebuilds) and meshes[-1][2] == s["rebuild"]["final_pores"]
    sizes = np.diff(f["cell_indptr"])
    faces = np.insert(meshes[-1][2] + f["cell_grains"], f["cell_indptr"][:-1], sizes)
    assert np.array_equal(last.faces, faces)
    lines = last.lines.reshape(-1, 3)[:, 1:]
    assert np.array_equal(lines, f["throat_conns"])


def _polygons(faces: np.ndarray) -> int:
    """How many polygons a VTK faces array [k, i1..ik, k, ...] holds."""
    count, at = 0, 0
    while at < faces.size:
        at += int(faces[at]) + 1
        count += 1
    return count


def test_rebuild_keys_are_checked_in_the_case():
    """Unknown modes, a strain out of (0, 1), a strain without rebuild and rebuilding
    on quasi-static flow are refused, each naming the field."""
    case = paper("S17")
    for changes, word in (
        ({"run.rebuild": "always"}, "RunSettings.rebuild"),
        ({"run.rebuild": "triangulation", "run.rebuild_strain": 0.0}, "rebuild_strain"),
        ({"run.rebuild": "triangulation", "run.rebuild_strain": 1.0}, "rebuild_strain"),
        ({"run.rebuild_strain": 0.01}, "rebuild_strain"),
        ({"run.rebuild": "triangulation", "run.flow_mode": "quasi-static"}, "flow_mode"),
    ):
        with pytest.raises(CaseError, match=word):
            case.replace(**changes)


def test_default_hash_is_mains_and_rebuild_changes_it():
    """With rebuild off (default or given) a case's hash and its sweep row's hash are
    the ones main computed before the keys existed (S17, S2 on a hexagonal pack, S40
    on a random pack: the values main gave at 92b72b0, Case.input_hash and
    hmpnm.jobs.rows.row_hash, on spring, main's default backend then); turning it
    on changes both, and so does the strain."""
    from hmpnm.jobs.rows import row_hash

    def on_spring(cid, **changes):
        return paper(cid).replace(**{"run.backend": "spring", **changes})

    s17 = on_spring("S17")
    main = {
        "S17": (s17, "7067d80318d405e1", "81208386ce3da4e3"),
        "S2": (on_spring("S2", **{"network.pack": "hexagonal"}), "2306e5e2e41aef6f", None),
        "S40": (
            on_spring("S40", **{"network.pack": "random", "network.n": 10}),
            "713f8bc9348427bb",
            None,
        ),
    }
    for case, digest, row in main.values():
        assert case.input_hash() == digest
        assert case.replace(**{"run.rebuild": "off"}).input_hash() == digest
        if row is not None:
            assert row_hash(case, {}) == row
    on = s17.replace(**{"run.rebuild": "triangulation"})
    strained = on.replace(**{"run.rebuild_strain": 0.01})
    assert len({s17.input_hash(), on.input_hash(), strained.input_hash()}) == 3
    assert row_hash(on, {}) != row_hash(s17, {})


def test_run_with_rebuild_off_is_the_default_run(tmp_path):
    """`--set run.rebuild=off` is the run without the key: the same summary (wall
    times aside), with no rebuild and one network."""
    import hmpnm

    case = paper("S17").replace(**{"network.n": 8})
    default = hmpnm.run(case)
    off = hmpnm.run(case.replace(**{"run.rebuild": "off"}))
    drop = lambda s: {k: v for k, v in s.items() if k not in ("wall_time_s",)}  # noqa: E731
    assert json.dumps(drop(default.summary), sort_keys=True, default=str) == json.dumps(
        drop(off.summary), sort_keys=True, default=str
    )
    rb = default.summary["rebuild"]
    assert rb["count"] == 0 and rb["rebuilds"] == [] and rb["final_pores"] is None
    assert 0 < rb["max_grain_travel_m"] <= default.summary["max_displacement_m"]
    assert default.outcome.network is None
    assert all(sn.network is default.network for sn in default.outcome.snapshots)


def test_sweep_reaches_the_key_through_set(cli, tmp_path):
    """`hmpnm sweep S17 --set run.rebuild=triangulation`: the run folder's summary
    says the rebuilds, the row's case hash is the case's with the key on."""
    out = tmp_path / "sw"
    res = cli(
        "sweep", "S17", "--backend", "contact", *SETS, "--out", str(out), "--quiet",
        cwd=tmp_path,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    s = json.loads((out / "runs" / "S17" / "summary.json").read_text())
    assert s["rebuild"]["count"] > 0
    (row,) = (out / "rows").glob("S17@*.json")
    assert s["input_hash"] == json.loads(row.read_text())["input_hash"]
    assert s["case_hash"] == _case().input_hash()
    assert (
        s["case_hash"]
        != _case().replace(**{"run.rebuild": "off", "run.rebuild_strain": None}).input_hash()
    )
