"""The default mechanics is the trustworthy one: `run` and `sweep` default to the
contact backend (every 25 events), `reproduce` to spring (the paper's model); the
quickstart runs the default and the README's first screen gives its answer and each
backend's measured distance from DEM, read from the committed CSVs."""

from __future__ import annotations

import re
from pathlib import Path

import pandas as pd
import pytest

import hmpnm
from hmpnm.case import paper
from hmpnm.case.resources import data_path

ROOT = Path(__file__).resolve().parent.parent


def _first_screen() -> str:
    """The README down to its first section heading."""
    text = (ROOT / "README.md").read_text()
    return text[: text.index("\n## ")]


def _pct(x: float) -> str:
    """A relative error as the README writes it: two significant digits."""
    return f"{float(f'{100 * x:.2g}'):g} %"


def test_run_and_sweep_default_to_contact_every_25_events(tmp_path):
    from hmpnm.jobs.sweep import sweep

    case = paper("S17").replace(**{"network.n": 6})
    assert case.run.backend == "contact" and case.run.coupling_every is None
    s = hmpnm.run(case).summary
    assert s["backend"] == "contact" and s["coupling"]["every_events"] == 25
    row = sweep([case], tmp_path / "s", executor="serial", save_runs=False).table.loc["S17"]
    assert row["backend"] == "contact" and row["coupling_every"] == 25


def test_reproduce_defaults_to_spring_the_papers_model(monkeypatch, tmp_path):
    from hmpnm.studies import reproduce as rp

    seen: dict = {}

    class Stop(Exception):
        pass

    def first_sweep(cases, out, **kw):
        seen.update(kw)
        raise Stop

    monkeypatch.setattr(rp, "sweep", first_sweep)
    with pytest.raises(Stop):
        rp.reproduce(tmp_path / "r", n=2)
    assert seen["backend"] == "spring"


def test_quickstart_runs_the_default_backend():
    script = (ROOT / "scripts" / "quickstart.sh").read_text()
    (command,) = [line for line in script.splitlines() if "-m hmpnm run" in line]
    assert "--backend" not in command


def test_readme_backend_lines_are_the_measured_errors():
    """Each backend's line gives its measured max |u| error against the converged DEM
    reference (data/model_errors.csv): contact at its default interval, spring at
    its own (every event); a case whose reference is not converged (S1) is not cited."""
    screen = _first_screen()
    table = pd.read_csv(data_path("model_errors.csv"))
    table = table[table["n"] == 20]  # the README quotes the n = 20 rows, as it says
    ok = table[table["reference_converged"]]
    assert set(table["case"]) - set(ok["case"]) == {"S1"}
    lines = {
        "contact": next(x for x in screen.splitlines() if x.startswith("- `contact`")),
        "spring": next(x for x in screen.splitlines() if x.startswith("- `spring`")),
    }
    for backend, method in (("contact", "contact, every 25"), ("spring", "spring, every event")):
        rows = ok[ok["method"] == method]
        assert len(rows) == 4
        for _, r in rows.iterrows():
            assert f"{_pct(r['err_max_u'])} on {r['case']}" in lines[backend], (method, r["case"])
        assert not re.search(r"\bS1\b", lines[backend])
    # the verdict spring gets wrong, and the contact run that flagged itself
    spring = ok[ok["method"] == "spring, every event"]
    assert list(spring.loc[~spring["same_deformed"], "case"]) == ["S17"]
    assert "S17, whose `deformed` verdict it gets wrong" in lines["spring"]
    contact = ok[ok["method"] == "contact, every 25"]
    assert list(contact.loc[contact["flagged"], "case"]) == ["S16"]
    assert "on S16, where it flags its result outside the model's validity" in lines["contact"]
    # nothing calls spring exact (the word near its name)
    assert not re.search(r"spring.{0,80}\bexact|\bexact.{0,80}spring", screen, re.S)


@pytest.mark.slow
def test_readme_quotes_the_default_runs_answer(cli, tmp_path):
    """The quickstart's line in the README is what `hmpnm run S17` prints, and the
    numbers beside it are the committed benchmark's (docs/data/bench_contact.csv)."""
    res = cli("run", "S17", "--out", str(tmp_path / "S17"), "--quiet", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    printed = res.stdout.splitlines()[0]
    screen = " ".join(_first_screen().split())
    quoted = re.search(r"Command 1 prints `([^`]*)`", screen).group(1)
    assert printed.startswith(quoted + ", "), (printed, quoted)
    gap = pd.read_csv(ROOT / "docs" / "data" / "bench_contact.csv")
    dem = gap[(gap["part"] == "convergence") & (gap["case"] == "S17") & (gap["n"] == 50)]
    (lig,) = dem.loc[dem["dem"] == "liggghts", "dem_max_u_mm"]
    assert f"LIGGGHTS coupled at the same interval gives {lig:.4g} mm" in screen
    ladder = gap[(gap["part"] == "ladder") & (gap["case"] == "S17") & (gap["n"] == 50)]
    ladder = ladder[ladder["dem"] == "spring"]
    (spring,) = ladder["max_u_mm"]
    (verdicts,) = ladder["verdicts"]
    assert verdicts == "deformed+fractured"
    assert f"(`--backend spring`) {spring:.3g} mm, deformed and fractured" in screen
