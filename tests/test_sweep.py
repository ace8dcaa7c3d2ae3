"""Sweeps: resumable after SIGKILL, dask LocalCluster, failures recorded, grids."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest

from hmpnm.case import grid_cases, paper
from hmpnm.jobs.sweep import load_rows, row_hash, sweep

COMPARE = [
    "status",
    "events",
    "saturation_at_breakthrough",
    "P_max_Pa",
    "max_displacement_m",
    "deformed",
    "input_hash",
]


def _small(ids=("S1", "S3", "S17"), n=10):
    return [paper(i).replace(**{"network.n": n}) for i in ids]


def _grid_file(tmp_path, n_seeds=10, n=16):
    p = tmp_path / "grid.toml"
    seeds = list(range(n_seeds))
    p.write_text(
        f'base = "S17"\nid = "kill"\n[set]\n"network.n" = {n}\n[grid]\n"network.seed" = {seeds}\n'
    )
    return p


def _cmd(grid, out):
    return [
        sys.executable,
        "-m",
        "hmpnm",
        "sweep",
        str(grid),
        "--out",
        str(out),
        "--workers",
        "1",
        "--no-save-runs",
        "--quiet",
    ]


def test_sweep_killed_midway_resumes_without_loss_or_repeat(tmp_path):
    grid = _grid_file(tmp_path)
    ids = [c.case_id for c, _ in grid_cases(grid)]
    ref_out = tmp_path / "ref"
    ref = subprocess.run(
        _cmd(grid, ref_out), capture_output=True, text=True, timeout=600, cwd=tmp_path
    )
    assert ref.returncode == 0, ref.stderr
    out = tmp_path / "killed"
    proc = subprocess.Popen(
        _cmd(grid, out),
        cwd=tmp_path,
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.time() + 300
    while time.time() < deadline:
        # rows as the sweep counts them: an atomic write's temporary file
        # (".<name>.XXXX.json", which pathlib's glob also matches) is not one yet
        if len(load_rows(out)) >= 2:
            break
        time.sleep(0.01)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    n_before = len(load_rows(out))
    assert 2 <= n_before < len(ids), "the kill must land mid-sweep"
    again = subprocess.run(
        _cmd(grid, out), capture_output=True, text=True, timeout=600, cwd=tmp_path
    )
    assert again.returncode == 0, again.stderr
    assert f"{n_before} already done" in again.stdout
    table = pd.read_csv(out / "results.csv", index_col=0)
    expect = pd.read_csv(ref_out / "results.csv", index_col=0)
    assert list(table.index) == ids  # every case exactly once, in order
    assert len(list((out / "rows").glob("*.json"))) == len(ids)
    pd.testing.assert_frame_equal(table[COMPARE], expect[COMPARE])
    assert not list(out.glob(".*tmp*")) and not list((out / "rows").glob(".*"))


def test_dask_local_cluster_gives_the_local_table(tmp_path):
    pytest.importorskip("dask.distributed")
    local = sweep(_small(), tmp_path / "local", executor="serial", save_runs=False)
    remote = sweep(_small(), tmp_path / "dask", executor="dask", workers=2, save_runs=False)
    assert remote.ran == 3 and remote.failed == 0
    pd.testing.assert_frame_equal(local.table[COMPARE], remote.table[COMPARE])


def test_failed_case_is_recorded_and_the_sweep_goes_on(tmp_path):
    ok = paper("S1").replace(**{"network.n": 8, "run.backend": "rigid", "case_id": "ok"})
    bad = paper("S17").replace(**{"network.n": 8, "run.backend": "spring", "case_id": "bad"})
    # An impossible mechanics tolerance makes the spring case fail; rigid has none.
    res = sweep(
        [ok, bad], tmp_path / "s", executor="serial", save_runs=False, backend_options={"tol": 0.0}
    )
    assert res.failed == 1 and res.ran == 2
    t = res.table
    assert t.loc["ok", "status"] == "ok"
    assert t.loc["bad", "status"] == "failed"
    assert "MechanicsDidNotConverge" in t.loc["bad", "error"]
    # A restart does not rerun the failure unless asked.
    again = sweep(
        [ok, bad], tmp_path / "s", executor="serial", save_runs=False, backend_options={"tol": 0.0}
    )
    assert again.ran == 0 and again.skipped == 2
    retry = sweep(
        [ok, bad],
        tmp_path / "s",
        executor="serial",
        save_runs=False,
        retry_failed=True,
        backend_options={"tol": 0.0},
    )
    assert retry.ran == 1 and retry.failed == 1  # only the failure runs again
    # other backend options are other inputs of the backend that reads them: the
    # spring case runs again and now converges; rigid reads no option, its row stands
    fixed = sweep([ok, bad], tmp_path / "s", executor="serial", save_runs=False)
    assert fixed.ran == 1 and fixed.skipped == 1 and fixed.failed == 0
    assert fixed.table.loc["bad", "status"] == "ok"


def test_row_hash_covers_contacts_factorization_default(monkeypatch):
    """A contact row's input hash names the factorization this install defaults to
    (CHOLMOD or SuperLU change results at tolerance level, S48 more): the same case
    hashes differently when the default changes, and the same as when asked for."""
    from hmpnm.backends import _cholmod
    from hmpnm.jobs.rows import row_hash

    case = paper("S17").replace(**{"network.n": 8, "run.backend": "contact"})
    monkeypatch.setattr(_cholmod, "available", lambda: True)
    with_cholmod = row_hash(case, {})
    assert with_cholmod == row_hash(case, {"backend_options": {"factorization": "cholmod"}})
    monkeypatch.setattr(_cholmod, "available", lambda: False)
    assert row_hash(case, {}) != with_cholmod
    assert row_hash(case, {}) == row_hash(case, {"backend_options": {"factorization": "superlu"}})


def test_changed_inputs_are_run_again(tmp_path):
    first = sweep(_small(("S1", "S2")), tmp_path / "s", executor="serial", save_runs=False)
    assert first.ran == 2
    changed = [
        paper("S1").replace(**{"network.n": 10}),
        paper("S2").replace(**{"network.n": 10, "network.seed": 4}),
    ]
    second = sweep(changed, tmp_path / "s", executor="serial", save_runs=False)
    assert second.ran == 1 and second.skipped == 1
    assert len(list((tmp_path / "s" / "rows").glob("S2@*.json"))) == 1
    assert second.table.loc["S2", "case_hash"] == changed[1].input_hash()
    assert second.table.loc["S2", "input_hash"] == row_hash(changed[1], {})


def test_grid_spec_is_a_cartesian_product_with_units(tmp_path):
    p = tmp_path / "g.toml"
    p.write_text(
        'base = "S17"\n[set]\n"network.n" = 8\n[grid]\n'
        '"grains.effective_modulus_kPa" = [500, 5000]\n"network.seed" = [0, 1, 2]\n'
    )
    pairs = grid_cases(p)
    assert len(pairs) == 6
    assert [c.case_id for c, _ in pairs] == [f"S17-g{i:03d}" for i in range(6)]
    moduli = sorted({c.grains.effective_modulus_Pa for c, _ in pairs})
    assert moduli == [5e5, 5e6]
    assert all(c.network.n == 8 for c, _ in pairs)
    res = sweep(pairs, tmp_path / "out", executor="serial", save_runs=False)
    assert list(res.table["param:network.seed"]) == [0, 1, 2, 0, 1, 2]
    assert np.all(res.table["status"] == "ok")


def test_cli_sweep_exit_status_and_table(cli, tmp_path):
    res = cli(
        "sweep",
        "S1",
        "S2",
        "--set",
        "network.n=8",
        "--out",
        str(tmp_path / "o"),
        "--quiet",
        cwd=tmp_path,
    )
    assert res.returncode == 0, res.stderr
    assert "2 run, 0 already done, 0 failed" in res.stdout
    t = pd.read_csv(tmp_path / "o" / "results.csv", index_col=0)
    assert list(t.index) == ["S1", "S2"]
    assert (tmp_path / "o" / "runs" / "S1" / "summary.json").exists()
    bad = cli("sweep", "S1", "--set", "network.q=8", "--out", str(tmp_path / "o2"), cwd=tmp_path)
    assert bad.returncode == 2 and "network.q" in bad.stderr


def test_results_csv_is_the_fold_of_every_row(tmp_path):
    out = tmp_path / "d"
    sweep(_small(("S17", "S18"), n=6), out, executor="serial", save_runs=False)
    res = sweep(_small(("S19",), n=6), out, executor="serial", save_runs=False)
    table = pd.read_csv(out / "results.csv", index_col=0)
    assert list(table.index) == ["S19", "S17", "S18"]  # this sweep's first, then the rest sorted
    assert list(res.table.index) == ["S19", "S17", "S18"]
    # a row whose file name does not carry its input hash is not a row of this folder
    good = next((out / "rows").glob("S17@*.json"))
    (out / "rows" / "S17@0123456789abcdef.json").write_text(good.read_text())
    assert set(load_rows(out)) == {"S17", "S18", "S19"}
    assert load_rows(out)["S17"]["input_hash"] == good.stem.split("@")[1]
    sweep(_small(("S18",), n=6), out, executor="serial", save_runs=False)
    table = pd.read_csv(out / "results.csv", index_col=0)
    assert list(table.index) == ["S18", "S17", "S19"]
    assert list(table["input_hash"]) == [load_rows(out)[i]["input_hash"] for i in table.index]


#: run() keywords that change a result and are passed beside the case, with a changed value.
OPTION_CHANGES = {
    "conductance_tol": 1e-3,
    "refine_coupling": False,
    "backend_options": {"tol": 1e-8},
    "save_every": 3,
}


@pytest.mark.parametrize(("option", "value"), list(OPTION_CHANGES.items()))
def test_resume_reruns_a_case_whose_options_changed(tmp_path, option, value):
    case = paper("S17").replace(**{"network.n": 6})
    out = tmp_path / "s"
    kw = {"executor": "serial", "save_runs": False}
    assert sweep([case], out, **kw).ran == 1
    # the defaults, spelt out, are the defaults
    same = sweep([case], out, **kw, conductance_tol=0, backend_options={})
    assert same.ran == 0 and same.skipped == 1
    changed = sweep([case], out, **kw, **{option: value})
    assert changed.ran == 1 and changed.skipped == 0
    again = sweep([case], out, **kw, **{option: value})
    assert again.ran == 0 and again.skipped == 1
    assert len(list((out / "rows").glob("S17@*.json"))) == 1


def test_every_run_keyword_is_in_the_row_hash_or_excluded_with_a_reason():
    import inspect

    from hmpnm.jobs import provenance as sw
    from hmpnm.jobs.run import RUN_OVERRIDES, run

    keywords = set(inspect.signature(run).parameters) - {"case"}
    hashed = set(RUN_OVERRIDES) | set(sw.RESULT_OPTIONS)
    assert set(OPTION_CHANGES) == set(sw.RESULT_OPTIONS)
    assert keywords == hashed | set(sw.EXCLUDED_OPTIONS)
    assert not hashed & set(sw.EXCLUDED_OPTIONS)
    assert all(len(why) > 10 for why in sw.EXCLUDED_OPTIONS.values())


# ---------------------------------------------------------------------------------
# issue 12: safe, honest outputs
# ---------------------------------------------------------------------------------
def _write_grid(path, values, key="network.n", base="S17", prefix="g"):
    path.write_text(f'base = "{base}"\nid = "{prefix}"\n[grid]\n"{key}" = {list(values)}\n')
    return path


def _popen(args, cwd):
    return subprocess.Popen(
        [sys.executable, "-m", "hmpnm", *args],
        cwd=cwd,
        start_new_session=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=dict(os.environ),
    )


def _wait_for(predicate, proc, timeout=120):
    deadline = time.time() + timeout
    while time.time() < deadline:
        if predicate():
            return True
        if proc.poll() is not None:
            return False
        time.sleep(0.005)
    return False


def _leftovers(out):
    return [p for p in out.rglob("*") if "tmp" in p.name or ".old-" in p.name]


@pytest.mark.parametrize(
    ("sig", "group", "code"),
    [(signal.SIGINT, False, 130), (signal.SIGTERM, False, 143), (signal.SIGINT, True, 130)],
    ids=["sigint", "sigterm", "ctrl-c-to-group"],
)
def test_a_signal_stops_the_sweep_keeps_rows_and_leaves_no_temp(tmp_path, sig, group, code):
    # one small case finishes first; five slow ones are running or queued when the signal lands
    grid = _write_grid(tmp_path / "g.toml", [6, 30, 30, 30, 30, 30])
    out = tmp_path / "o"
    proc = _popen(["sweep", str(grid), "--out", str(out), "--workers", "2", "--quiet"], tmp_path)
    rows = out / "rows"
    assert _wait_for(lambda: rows.is_dir() and load_rows(out), proc), proc.stderr
    finished = set(load_rows(out))
    if group:
        os.killpg(proc.pid, sig)
    else:
        proc.send_signal(sig)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == code, stderr
    kept = load_rows(out)
    # at once: the cases running at the signal were stopped, not waited for
    assert set(kept) == finished, (finished, set(kept))
    assert 1 <= len(kept) < 6
    lines = [line for line in stderr.splitlines() if "interrupted" in line]
    assert len(lines) == 1 and f"{len(kept)} of 6 cases finished" in lines[0], stderr
    table = pd.read_csv(out / "results.csv", index_col=0)
    ids = [f"g-g{i:03d}" for i in range(6)]
    assert list(table.index) == [i for i in ids if i in kept]
    assert (table["status"] == "ok").all()
    # a run folder exists exactly for each kept row, and nothing half-written remains
    assert {p.name for p in (out / "runs").iterdir()} == set(kept)
    assert all((out / "runs" / i / "summary.json").is_file() for i in kept)
    assert _leftovers(out) == []


def test_a_busy_folder_keeps_a_second_sweep_out_and_a_crash_leaves_no_lock(tmp_path, cli):
    # long enough (one worker, 12 cases of a few seconds) to outlast three refused calls
    grid = _write_grid(tmp_path / "slow.toml", [40] * 12)
    out = tmp_path / "r" / "sweep"
    first = _popen(["sweep", str(grid), "--out", str(out), "--workers", "1", "--quiet"], tmp_path)
    try:
        # rows/ is made once the sweep holds the folder
        assert _wait_for(lambda: (out / "rows").is_dir(), first), first.stderr
        second = cli("sweep", "S17", "--set", "network.n=6", "--out", str(out), timeout=120)
        assert second.returncode == 2, second.stdout + second.stderr
        assert len(second.stderr.strip().splitlines()) == 1
        assert f"pid {first.pid}" in second.stderr
        # r holds a sweep's folder, not a report: reproduce refuses it before any lock.
        third = cli("reproduce", "--out", str(tmp_path / "r"), "--n", "6", "--quiet", timeout=120)
        assert third.returncode == 2, third.stdout + third.stderr
        assert "holds no earlier `hmpnm reproduce` output" in third.stderr
        assert len(third.stderr.strip().splitlines()) == 1
        # a reproduction over the busy sweep folder itself is kept out by the lock
        fourth = cli("reproduce", "--out", str(out), "--n", "6", "--quiet", timeout=120)
        assert fourth.returncode == 2, fourth.stdout + fourth.stderr
        assert len(fourth.stderr.strip().splitlines()) == 1
        assert first.poll() is None, "the first sweep must still be running"
    finally:
        first.kill()  # a crash: SIGKILL, no cleanup of its own
        first.communicate(timeout=30)
    after = cli("sweep", "S17", "--set", "network.n=6", "--out", str(out), "--quiet", timeout=120)
    assert after.returncode == 0, after.stderr
    assert "1 run" in after.stdout
    assert _leftovers(out) == []


def _mark_invalid(monkeypatch, ids, reasons=("overlap beyond a grain radius", "Ca too high")):
    from hmpnm.jobs import rows as sw

    real = sw.run

    def run(case, **kw):
        result = real(case, **kw)
        if case.case_id in ids:
            result.summary["valid"] = False
            result.summary["validity_reasons"] = list(reasons)
        else:
            result.summary["valid"] = True
            result.summary["validity_reasons"] = []
        return result

    monkeypatch.setattr(sw, "run", run)


def test_rows_outside_the_model_validity_are_counted_apart(tmp_path, monkeypatch, capsys):
    from hmpnm.cli import main

    _mark_invalid(monkeypatch, {"S18"})
    res = sweep(_small(("S17", "S18"), n=6), tmp_path / "s", executor="serial", save_runs=False)
    assert res.invalid == 1 and res.failed == 0
    rows = load_rows(tmp_path / "s")
    assert rows["S18"]["valid"] is False and rows["S17"]["valid"] is True
    assert rows["S18"]["validity_reasons"] == "overlap beyond a grain radius; Ca too high"
    table = pd.read_csv(tmp_path / "s" / "results.csv", index_col=0)
    assert list(table["valid"]) == [True, False]
    # an old row without the fields is a valid one
    old = tmp_path / "old"
    (old / "rows").mkdir(parents=True)
    row = dict(rows["S17"])
    del row["valid"], row["validity_reasons"]
    (old / "rows" / f"S17@{row['input_hash']}.json").write_text(json.dumps(row))
    assert load_rows(old)["S17"]["valid"] is True
    # the CLI's summary line
    args = ["sweep", "S18", "--set", "network.n=6", "--out", str(tmp_path / "c")]
    code = main([*args, "--executor", "serial", "--quiet", "--no-save-runs"])
    assert code == 0
    assert "1 outside the model's validity" in capsys.readouterr().out


def test_cli_sweep_seeds_runs_each_case_per_seed_and_counts_the_verdicts(cli, tmp_path):
    """--seeds 0-2: three runs per case (ids CASE-sK, each on its network seed) and
    seeds.csv with, per case, the deformed count and max |u| mean ± sample sd of
    those three rows of results.csv."""
    import pandas as pd

    out = tmp_path / "sw"
    args = ("S17", "S48", "--set", "network.n=10", "--seeds", "0-2", "--executor", "serial")
    res = cli("sweep", *args, "--out", str(out), "--quiet", "--no-save-runs")
    assert res.returncode == 0, res.stderr
    runs = pd.read_csv(out / "results.csv").set_index("case_id")
    assert sorted(runs.index) == sorted(f"{c}-s{k}" for c in ("S17", "S48") for k in range(3))
    assert [int(runs.loc[f"S17-s{k}", "param:network.seed"]) for k in range(3)] == [0, 1, 2]
    seeds = pd.read_csv(out / "seeds.csv").set_index("case")
    for cid in ("S17", "S48"):
        mine = runs.loc[[f"{cid}-s{k}" for k in range(3)]]
        u = mine["max_displacement_m"].to_numpy()
        assert seeds.loc[cid, "deformed_seeds"] == int(mine["deformed"].astype(bool).sum())
        assert seeds.loc[cid, "max_displacement_m"] == pytest.approx(u.mean(), rel=1e-12)
        assert seeds.loc[cid, "max_displacement_sd_m"] == pytest.approx(u.std(ddof=1), rel=1e-12)
        assert f"{cid} over 3 seeds: deformed" in res.stdout
    # the seeds really differ: three networks, three answers
    assert runs.loc[["S17-s0", "S17-s1", "S17-s2"], "max_displacement_m"].nunique() == 3


def test_cli_run_seeds_is_a_sweep_of_one_case(cli, tmp_path):
    out = tmp_path / "r"
    res = cli("run", "S15", "--seeds", "0,3", "--out", str(out), "--quiet")
    assert res.returncode == 0, res.stderr
    assert (out / "results.csv").is_file() and (out / "seeds.csv").is_file()
    assert "S15 over 2 seeds: deformed 0 of 2" in res.stdout


def test_a_seed_outside_validity_is_no_answer_and_is_counted_apart(capsys, tmp_path):
    # Five seeds, three flagged (they moved a grain a diameter): the counts, the mean
    # and the sd are those of the two valid seeds, the flagged ones said apart (the
    # line once read "deformed 5 of 5 … 1.895 ± 0.54 mm, some seeds outside validity").
    from types import SimpleNamespace

    import pandas as pd

    from hmpnm.cli.commands import _report_seeds
    from hmpnm.studies.reproduce import aggregate_seeds

    u = [1.30e-3, 1.42e-3, 2.2e-3, 2.4e-3, 2.16e-3]
    valid = [True, True, False, False, False]
    table = pd.DataFrame(
        {
            "status": "ok", "error": "", "max_displacement_m": u,
            "deformed": [False, True, True, True, True], "fractured": False,
            "valid": valid, "validity_reasons": ["", "", "moved", "moved", "moved"],
            "overlap_beyond_radius": False,
        },
        index=[f"S16-s{k}" for k in range(5)],
    )  # fmt: skip
    agg = aggregate_seeds(table, ["S16"], range(5)).loc["S16"]
    assert agg["valid_seeds"] == 2 and not agg["valid"]
    assert agg["deformed_seeds"] == 1 and not agg["deformed"]  # 1 of 2, not 4 of 5
    assert agg["max_displacement_m"] == pytest.approx(1.36e-3, rel=1e-12)
    assert agg["max_displacement_sd_m"] == pytest.approx(0.12e-3 / 2**0.5, rel=1e-12)
    pairs = [(SimpleNamespace(case_id="S16"), {})]
    _report_seeds(table, pairs, list(range(5)), tmp_path)
    line = capsys.readouterr().out.splitlines()[0]
    assert line == (
        "  S16 over 5 seeds: deformed 1 of 2 valid seeds, fractured 0 of 2 valid seeds, "
        "max |u| 1.36 ± 0.085 mm (mean ± sd of those; 3 of 5 seeds outside validity, "
        "no answer)"
    )
    table["valid"] = False
    _report_seeds(table, pairs, list(range(5)), tmp_path)
    assert capsys.readouterr().out.splitlines()[0] == (
        "  S16 over 5 seeds: every seed outside the model's validity (seeds.csv)"
    )


def test_one_valid_seed_is_reported_without_a_spread_and_flags_come_from_it(capsys, tmp_path):
    # One valid seed of three: no "± nan"; the flagged seed 0's unstable and overlap
    # flags are not the case's (its numbers are the valid seed's).
    from types import SimpleNamespace

    import pandas as pd

    from hmpnm.cli.commands import _report_seeds
    from hmpnm.studies.reproduce import aggregate_seeds

    table = pd.DataFrame(
        {
            "status": "ok", "error": "", "max_displacement_m": [2e-3, 1.3e-3, 2.2e-3],
            "deformed": [True, True, True], "fractured": False,
            "valid": [False, True, False], "validity_reasons": ["moved", "", "moved"],
            "overlap_beyond_radius": [True, False, True], "unstable": [True, False, False],
        },
        index=[f"S16-s{k}" for k in range(3)],
    )  # fmt: skip
    agg = aggregate_seeds(table, ["S16"], range(3)).loc["S16"]
    assert agg["valid_seeds"] == 1 and agg["max_displacement_m"] == 1.3e-3
    assert not agg["overlap_beyond_radius"] and not agg["unstable"]
    _report_seeds(table, [(SimpleNamespace(case_id="S16"), {})], [0, 1, 2], tmp_path)
    assert capsys.readouterr().out.splitlines()[0] == (
        "  S16 over 3 seeds: deformed 1 of 1 valid seed, fractured 0 of 1 valid seed, "
        "max |u| 1.3 mm (the one valid seed's; 2 of 3 seeds outside validity, no answer)"
    )
