"""Safe, honest outputs: --out never touches what hmpnm did not write, outputs appear
whole or not at all (a full disk too), files follow the umask, case ids cannot
escape, results outside the model's validity say so, and named errors are raised."""

from __future__ import annotations

import os
import stat
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import hmpnm
from hmpnm.case import case_to_toml, paper
from hmpnm.errors import CaseError, FlowDidNotConverge
from hmpnm.physics.validity import ValidityLimits, oscillations, validity_reasons


def _case_file(tmp_path: Path, case_id: str = "small", **changes) -> Path:
    case = paper("S17").replace(**{"network.n": 6, "case_id": case_id, **changes})
    path = tmp_path / f"{case_id}.toml"
    path.write_text(case_to_toml(case))
    return path


def _tree(root: Path) -> dict[str, bytes | None]:
    """Every path under ``root`` with its bytes (None for folders)."""
    return {
        p.relative_to(root).as_posix(): (None if p.is_dir() else p.read_bytes())
        for p in sorted(root.rglob("*"))
    }


def _one_line(res: subprocess.CompletedProcess) -> str:
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert "Traceback" not in res.stderr
    return lines[0]


# ---------------------------------------------------------------------------------
# --out
# ---------------------------------------------------------------------------------
def test_out_refuses_a_folder_of_user_files_and_touches_nothing(tmp_path, cli):
    case = _case_file(tmp_path)
    d = tmp_path / "d"
    d.mkdir()
    (d / "thesis.txt").write_text("x")
    before = _tree(tmp_path)
    res = cli("run", str(case), "--out", str(d), "--quiet")
    assert res.returncode == 2
    assert str(d) in _one_line(res)
    assert _tree(tmp_path) == before


def test_out_refuses_an_existing_file(tmp_path, cli):
    case = _case_file(tmp_path)
    f = tmp_path / "results"
    f.write_text("mine")
    before = _tree(tmp_path)
    res = cli("run", str(case), "--out", str(f), "--quiet")
    assert res.returncode == 2
    assert "not a folder" in _one_line(res)
    assert _tree(tmp_path) == before


def test_out_rerun_needs_overwrite_and_replaces_only_its_own_files(tmp_path, cli):
    case = _case_file(tmp_path)
    out = tmp_path / "run"
    assert cli("run", str(case), "--out", str(out), "--quiet").returncode == 0
    assert (out / "vtk" / "run.pvd").is_file() and (out / "figures").is_dir()
    first = _tree(out)
    res = cli("run", str(case), "--out", str(out), "--quiet")
    assert res.returncode == 2 and "--overwrite" in _one_line(res)
    assert _tree(out) == first
    res = cli("run", str(case), "--out", str(out), "--quiet", "--overwrite", "--no-vtk")
    assert res.returncode == 0, res.stderr
    assert not (out / "vtk").exists() and (out / "summary.json").is_file()
    # A file of the user's inside the output folder: even --overwrite refuses.
    (out / "notes.txt").write_text("keep me")
    before = _tree(out)
    res = cli("run", str(case), "--out", str(out), "--quiet", "--overwrite")
    assert res.returncode == 2 and "notes.txt" in _one_line(res)
    assert _tree(out) == before
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_library_write_refuses_a_foreign_folder(tmp_path):
    res = hmpnm.run(paper("S17").replace(**{"network.n": 4}))
    (tmp_path / "data.csv").write_text("1,2")
    with pytest.raises(CaseError, match="is not empty"):
        res.write(tmp_path)
    assert [p.name for p in tmp_path.iterdir()] == ["data.csv"]


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["run", "CASE", "--out", "/proc/x"], "/proc"),
        (["run", "CASE", "--out", "."], "--out ."),
        (["dimensionless", "S1", "--out", "/proc/x.csv"], "/proc"),
        (["regime-map", "--out", "DIR"], "is a folder"),
        (["regime-map", "--out", "FILE"], "--overwrite"),
        (["sweep", "CASE", "--out", "FILE"], "not a folder"),
    ],
)
def test_out_path_problems_are_one_line_exit_2(tmp_path, cli, argv, needle):
    case = _case_file(tmp_path)
    (tmp_path / "DIR").mkdir()
    (tmp_path / "FILE").write_text("mine")
    argv = [str(case) if a == "CASE" else a for a in argv]
    before = _tree(tmp_path)
    res = cli(*argv, cwd=tmp_path)
    assert res.returncode == 2, res.stderr
    assert needle in _one_line(res)
    assert _tree(tmp_path) == before


@pytest.mark.parametrize("out", [".", "", "..", "sub/.."])
def test_out_that_names_no_folder_of_its_own_is_refused_before_the_run(tmp_path, cli, out):
    # In an empty folder `--out .` passed the checks, ran, then failed at the rename
    # with a traceback ("PosixPath('.') has an empty name") and the work was lost.
    case = _case_file(tmp_path)
    cwd = tmp_path / "empty"
    (cwd / "sub").mkdir(parents=True)
    res = cli("run", str(case), "--out", out, cwd=cwd)
    assert res.returncode == 2, res.stderr
    assert "name the output folder itself" in _one_line(res)
    assert [p.name for p in cwd.iterdir()] == ["sub"] and not any((cwd / "sub").iterdir())


@pytest.mark.parametrize(
    ("make", "needle"),
    [
        (lambda d: Path("/dev/zero"), "not a regular file"),  # an unbounded read once
        (lambda d: (os.mkfifo(d / "f.toml"), d / "f.toml")[1], "not a regular file"),  # hung
        (lambda d: _write(d / "big.toml", "x = '" + "a" * 2**20 + "'\n"), "over 1 MiB"),
        (
            lambda d: _write(d / "g.toml", 'base = "S17"\nset = 3\n[grid]\n"network.seed" = [0]\n'),
            "[set] must be a table",  # a traceback once
        ),
        (
            lambda d: _write(
                d / "g.toml",
                f'base = "S17"\n[grid]\n"network.seed" = {list(range(1000))}\n'
                f'"network.disorder" = {[k / 1000 for k in range(1000)]}\n',
            ),
            "makes 1000000 cases; at most 10000",  # still building cases after 90 s once
        ),
    ],
)
def test_case_and_grid_files_are_read_bounded_and_refused_in_one_line(tmp_path, cli, make, needle):
    spec = make(tmp_path)
    before = sorted(p.name for p in tmp_path.iterdir())  # (reading a FIFO would hang)
    res = cli("sweep", str(spec), "--out", str(tmp_path / "sw"), timeout=60)
    assert res.returncode == 2, res.stderr
    assert needle in _one_line(res)
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def test_out_read_only_folder_is_one_line_exit_2(tmp_path, cli):
    if os.geteuid() == 0:
        # root writes through mode bits; a read-only bind mount would be needed.
        ro = tmp_path / "ro"
        ro.mkdir()
        made = subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(ro)])
        if made.returncode != 0:
            pytest.skip("cannot make a read-only mount here (mount refused)")
    else:
        ro = tmp_path / "ro"
        ro.mkdir(mode=0o555)
    try:
        res = cli("run", str(_case_file(tmp_path)), "--out", str(ro / "x"), "--quiet")
        assert res.returncode == 2
        assert str(ro) in _one_line(res)
    finally:
        if os.geteuid() == 0:
            subprocess.run(["umount", str(ro)])


def test_full_disk_is_one_line_no_temp_folder_no_native_abort(tmp_path, cli):
    full = tmp_path / "full"
    full.mkdir()
    if os.geteuid() != 0:
        pytest.skip("mounting a small tmpfs needs root")
    made = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=200k", "tmpfs", str(full)])
    if made.returncode != 0:
        pytest.skip("cannot mount a tmpfs here (mount refused)")
    try:
        case = _case_file(tmp_path, **{"network.n": 30})
        res = cli("run", str(case), "--out", str(full / "out"), "--quiet")
        assert res.returncode == 1, (res.returncode, res.stderr[-500:])
        line = _one_line(res)
        assert "No space left on device" in line and str(full) in line
        assert list(full.iterdir()) == []  # no half output, no hidden temp folder
    finally:
        subprocess.run(["umount", str(full)])


@pytest.mark.parametrize(
    ("umask", "file_mode", "dir_mode"), [(0o022, 0o644, 0o755), (0o077, 0o600, 0o700)]
)
def test_outputs_follow_the_umask(tmp_path, umask, file_mode, dir_mode):
    case = _case_file(tmp_path)
    out = tmp_path / "out"
    code = (
        f"import os, sys; os.umask({umask}); from hmpnm.cli import main; "
        f"sys.exit(main(['run', {str(case)!r}, '--out', {str(out)!r}, '--quiet']))"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    paths = [out, *out.rglob("*")]
    assert {stat.S_IMODE(p.stat().st_mode) for p in paths if p.is_file()} == {file_mode}
    assert {stat.S_IMODE(p.stat().st_mode) for p in paths if p.is_dir()} == {dir_mode}


# ---------------------------------------------------------------------------------
# case ids
# ---------------------------------------------------------------------------------
@pytest.mark.parametrize("bad", ["/abs/dir", "../../x", "a/b", ".hidden", "a\nb", "a b", ""])
def test_case_id_pattern_is_checked_where_a_case_is_read(tmp_path, cli, bad):
    with pytest.raises(CaseError, match="letters, digits"):
        paper("S17").replace(case_id=bad)
    text = case_to_toml(paper("S17").replace(**{"network.n": 4}))
    escaped = bad.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
    text = text.replace('id = "S17"', f'id = "{escaped}"')
    path = tmp_path / "c.toml"
    path.write_text(text)
    before = _tree(tmp_path)
    for argv in (["run", str(path)], ["sweep", str(path), "--out", str(tmp_path / "s")]):
        res = cli(*argv, "--quiet", cwd=tmp_path)
        assert res.returncode == 2, res.stderr
        assert "id" in _one_line(res)
    assert _tree(tmp_path) == before
    assert not Path("/abs/dir").exists()


def test_case_file_name_that_is_no_id_needs_an_id(tmp_path):
    from hmpnm.case import load_case

    text = case_to_toml(paper("S17")).replace('id = "S17"\n', "")
    path = tmp_path / "my case.toml"
    path.write_text(text)
    with pytest.raises(CaseError, match="add id"):
        load_case(path)


# ---------------------------------------------------------------------------------
# validity
# ---------------------------------------------------------------------------------
def _reasons(**over):
    kw = dict(
        radius=1e-3,
        domain_size=0.1,
        max_overlap=1e-4,
        max_displacement=1e-4,
        fractured=False,
        inlet_pressure=[1000.0, 1100.0, 1050.0, 1200.0],
        arrays={"p": np.ones(3)},
    )
    kw.update(over)
    return validity_reasons(**kw)


def test_validity_each_limit_trips_alone_and_only_past_its_bound():
    lim = ValidityLimits()
    assert _reasons() == []
    a, d, side = 1e-3, 2e-3, 0.1
    assert _reasons(max_overlap=lim.overlap_over_radius * a * 0.999) == []
    assert "Hertz" in _reasons(max_overlap=lim.overlap_over_radius * a * 1.001)[0]
    assert _reasons(max_displacement=lim.displacement_over_domain * side * 0.999) == []
    assert "domain" in _reasons(max_displacement=lim.displacement_over_domain * side * 1.001)[0]
    u = lim.displacement_over_diameter_open * d * 1.001
    assert _reasons(max_displacement=u) == []  # not fractured: a diameter is fine
    assert "fractured" in _reasons(max_displacement=u, fractured=True)[0]
    assert "non-finite" in _reasons(arrays={"p": np.array([1.0, np.nan])})[0]
    assert "non-finite" in _reasons(max_displacement=np.inf)[0]
    f = lim.oscillation_factor * 1.01
    saw = [1e3 * f ** (k % 2) for k in range(lim.oscillation_events + 2)]
    assert oscillations(saw, lim.oscillation_factor) == lim.oscillation_events
    assert "oscillates" in _reasons(inlet_pressure=saw)[0]
    assert _reasons(inlet_pressure=saw[:-1]) == []  # one swing fewer
    rising = [1e3 * f**k for k in range(20)]  # big jumps, but no see-saw
    assert _reasons(inlet_pressure=rising) == []
    assert _reasons(unstable_at_event=None) == []
    assert "event 7" in _reasons(unstable_at_event=7)[0]


def test_result_outside_validity_keeps_outputs_says_so_and_exits_3(tmp_path, cli):
    # γ = 10 N/m on grains of E* = 5 kPa (σ' = 250 Pa: the pre-stress overlap is
    # S1's 0.36 radii; past 0.5 the grains would be held): on spring the first
    # mechanics solve is past every grain limit, so the grains are held from there on.
    case = _case_file(
        tmp_path,
        "soft",
        **{
            "fluids.interfacial_tension_N_per_m": 10.0,
            "grains.effective_modulus_Pa": 5e3,
            "grains.confining_stress_Pa": 250.0,
        },
    )
    out = tmp_path / "out"
    res = cli("run", str(case), "--backend", "spring", "--out", str(out), "--quiet")
    assert res.returncode == 3, res.stderr
    line = _one_line(res)
    assert line.startswith("outside the model's validity: ")
    assert "the grains were held after event" in line
    import json

    s = json.loads((out / "summary.json").read_text())
    assert s["valid"] is False
    assert any("Hertz" in r for r in s["validity_reasons"])
    assert any("of the domain" in r for r in s["validity_reasons"])
    assert any("grain diameters" in r for r in s["validity_reasons"])
    assert (out / "fields.npz").is_file()


def test_paper_case_inside_validity_is_valid():
    s = hmpnm.run(paper("S17").replace(**{"network.n": 10})).summary
    assert s["valid"] is True and s["validity_reasons"] == []


# ---------------------------------------------------------------------------------
# named errors, fidelity's rigid check, compare's interval
# ---------------------------------------------------------------------------------
def test_flow_did_not_converge_is_raised_by_an_active_set_cut_short():
    from hmpnm import network
    from hmpnm.flow import DynamicDrainage
    from hmpnm.jobs.run import drainage_inputs

    case = paper("S17").replace(**{"network.n": 10})
    engine = DynamicDrainage(network.from_case(case), **drainage_inputs(case), max_iterations=1)
    with pytest.raises(FlowDidNotConverge, match="did not converge in 1 iterations"):
        engine.run()


def test_fidelity_rigid_check_uses_every_pores_peak_pressure_over_all_events(monkeypatch):
    from hmpnm import network
    from hmpnm.backends.base import pack_spec
    from hmpnm.backends.spring import SpringBackend
    from hmpnm.jobs import fidelity
    from hmpnm.jobs.run import make_engine
    from hmpnm.physics import force_matrix

    # a measured table under which auto picks rigid for S1 (the shipped one never
    # does: rigid's max |u| error is 100 %), to exercise the rigid check
    row = {
        "case": "X",
        "n": 12,
        "load_regime": "none",
        "rung": "rigid",
        "method": "rigid, dynamic",
        "coupling_every": 1,
        "pressure_tol_pc": None,
        "conductance_tol": 0.0,
        "err_max_u": 0.0,
        "model_err_max_u": 0.0,
        "same_deformed": True,
        "flagged": False,
        "wall_s": 0.1,
        "reference_interval": 1,
    }
    monkeypatch.setattr(fidelity, "model_errors", lambda: [row])
    case = paper("S1").replace(**{"network.n": 12})  # capillary-weak
    res = hmpnm.run(case, fidelity="auto")
    rec = res.summary["fidelity"]
    assert rec["backend"] == "rigid"
    # The same flow, stepped by hand with the full field at every event.
    net = network.from_case(res.case)
    engine = make_engine(res.case, net)
    peak = np.zeros(net.n_pores)
    while not engine.done:
        engine.step(want_pressure=True)
        peak = np.maximum(peak, engine.pressure)
    snap_peak = np.max([s.pressure for s in res.outcome.snapshots], axis=0)
    assert np.all(peak >= snap_peak - 1e-9) and np.any(peak > snap_peak * (1 + 1e-6))
    np.testing.assert_allclose(res.outcome.peak_pressure, peak, rtol=1e-12, atol=1e-9)
    spec = pack_spec(net, res.case)
    fmat = force_matrix(net.pore_particles, net.grain_radius, net.n_particles)
    with SpringBackend() as be:
        be.build(spec)
        be.apply_forces((fmat @ peak).reshape(2, -1).T)
        be.solve()
        u = float(np.hypot(*(be.positions() - spec.positions).T).max())
    assert rec["rigid_check_max_displacement_m"] == pytest.approx(u, rel=1e-9)


def test_compare_runs_every_backend_at_exactly_the_requested_interval():
    info = hmpnm.compare(
        paper("S17").replace(**{"network.n": 20}), ["spring", "rigid"], coupling_every=25
    )
    table = info["table"]
    assert list(table["coupling_every"]) == [25, 25]
    for b, r in info["results"].items():
        events = r.summary["events"]
        expected = -(-events // 25) if b == "spring" else 0  # rigid never solves mechanics
        assert r.summary["coupling_steps"] == expected, b
        # Too-coarse steps are reported, but the interval is never changed.
        assert all(c["refined_to"] == 25 for c in r.summary["coupling_refinements"]), b
        assert table.loc[b, "coupling_steps"] == r.summary["coupling_steps"]


# ---------------------------------------------------------------------------------
# CLI options and pipes
# ---------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["run", "CASE", "--conductance-tol", "-1"], "--conductance-tol"),
        (["run", "CASE", "--conductance-tol", "nan"], "--conductance-tol"),
        (["run", "CASE", "--conductance-tol", "1e9"], "--conductance-tol"),
        (["run", "CASE", "--coupling-pressure-tol", "inf"], "--coupling-pressure-tol"),
        (["run", "CASE", "--coupling-pressure-tol", "0"], "--coupling-pressure-tol"),
        (["run", "CASE", "--coupling-every", "0"], "--coupling-every"),
        (["run", "CASE", "--max-events", "-5"], "--max-events"),
        (["run", "CASE", "--backend", "abaqus"], "abaqus"),
        (["compare", "CASE", "--n", "0"], "--n"),
        (["compare", "CASE", "--backends", "spring,foo"], "foo"),
        (["render", "CASE", "--event", "0"], "--event"),
        (["chart", "speed-accuracy", "--n", "1"], "--n"),
        (["sweep", "CASE", "--workers", "-1"], "--workers"),
        (["sweep", "CASE", "--workers", "0"], "--workers"),
        (["reproduce", "--n", "1"], "--n"),
        (["reproduce", "--n", "4", "--backend", "abaqus", "--out", "rp"], "abaqus"),
        (["sweep", "CASE", "--backend", "abaqus", "--out", "sw"], "abaqus"),
        (["sweep", "CASE", "--scheduler", "foo", "--out", "sw"], "--scheduler"),
        (["sweep", "CASE", "--scheduler", "tcp://localhost:99999", "--out", "sw"], "port 99999"),
        # refused before the list is built (it was a MemoryError after 7.8 GB)
        (["sweep", "CASE", "--seeds", "0-99999999999", "--out", "sw"], "1 to 100 distinct"),
        (["run", "CASE", "--set", "network.n=8\n[x]\ny=1"], "the value is one line"),
        (["run", "CASE", "--set", "network.n=8", "--set", "network.n=9"], "given twice"),
        (["compare", "CASE", "--backends", "spring,spring"], "spring named twice"),
        (["run", "CASE", "--out", "x" * 300], "300 bytes long; at most 241"),
    ],
)
def test_cli_option_out_of_range_is_one_line_exit_2(tmp_path, cli, argv, needle):
    case = _case_file(tmp_path)
    argv = [str(case) if a == "CASE" else a for a in argv]
    before = _tree(tmp_path)
    res = cli(*argv, cwd=tmp_path)
    assert res.returncode == 2, res.stderr
    assert needle in _one_line(res)
    assert _tree(tmp_path) == before


def test_contact_angle_in_degrees_is_refused_against_a_range_in_degrees(tmp_path):
    from hmpnm.case import load_case

    text = case_to_toml(paper("S17")).replace("contact_angle_deg = 0.0", "contact_angle_deg = 90")
    assert "contact_angle_deg = 90" in text
    path = tmp_path / "c.toml"
    path.write_text(text)
    with pytest.raises(CaseError) as info:
        load_case(path)
    assert "contact_angle_deg = 90" in str(info.value)
    assert "[0, 90) deg" in str(info.value)


def test_output_into_a_closed_pipe_is_no_traceback():
    res = subprocess.run(
        f"{sys.executable} -m hmpnm cases | head -1",
        shell=True,
        capture_output=True,
        text=True,
    )
    assert res.stdout.count("\n") == 1
    assert "Traceback" not in res.stderr and "BrokenPipe" not in res.stderr


@pytest.mark.parametrize("command", ["sweep", "reproduce"])
def test_sweep_and_reproduce_refuse_a_folder_of_user_files(tmp_path, cli, command):
    d = tmp_path / "d"
    d.mkdir()
    (d / "thesis.txt").write_text("x")
    before = _tree(tmp_path)
    argv = ["sweep", "S17", "--set", "network.n=4"] if command == "sweep" else ["reproduce"]
    res = cli(*argv, "--out", str(d), "--quiet")
    assert res.returncode == 2
    assert str(d) in _one_line(res)
    assert _tree(tmp_path) == before


@pytest.mark.parametrize("backend", ["spring", "contact"])
def test_a_pack_overlapped_past_hertz_before_injection_is_held_and_invalid(backend):
    """S36: σ' = 250 kPa on E* = 500 kPa grains overlaps them by h0 = 1.65 a before
    any fluid moves (Hertz: F0 = 4a²σ' per contact, h0 = (3F0 / (4E* √(a/2)))^⅔; the
    contact law's range ends at 0.5 a). No contact law has a pack to solve there: the
    grains are held, the flow runs to breakthrough, the result is outside validity."""
    from hmpnm.case import paper

    g = paper("S36").grains
    f0 = 4 * g.radius_m**2 * g.confining_stress_Pa
    h0 = (3 * f0 / (4 * g.effective_modulus_Pa * (g.radius_m / 2) ** 0.5)) ** (2 / 3)
    assert h0 / g.radius_m == pytest.approx(1.651, abs=1e-3)
    s = hmpnm.run(paper("S36").replace(**{"network.n": 8}), backend=backend).summary
    assert "1.65 radii" in s["mechanics_held"]
    assert s["coupling_steps"] == 0 and s["max_displacement_m"] == 0.0
    assert s["breakthrough"] and not s["valid"]
    assert any("Hertz" in r for r in s["validity_reasons"])
    s17 = hmpnm.run(paper("S17").replace(**{"network.n": 8}), backend=backend).summary
    assert s17["mechanics_held"] is None and s17["coupling_steps"] > 0
