"""The command line: cases, dimensionless, regime-map."""

from __future__ import annotations

import pandas as pd
from conftest import assert_png_not_blank


def test_cases_lists_all_fifty(cli):
    res = cli("cases")
    assert res.returncode == 0, res.stderr
    table, footer = res.stdout.split("\n\n", 1)
    ids = [line.split()[0] for line in table.splitlines()[2:]]
    assert ids == [f"S{i}" for i in range(1, 51)]
    assert "--set network.pack=random" in footer


def test_dimensionless_prints_and_writes_csv(cli, tmp_path):
    out = tmp_path / "t.csv"
    res = cli("dimensionless", "--out", str(out))
    assert res.returncode == 0, res.stderr
    assert "largest relative error against the paper" in res.stdout
    worst = float(res.stdout.split("paper:")[-1].strip().rstrip("%"))
    assert worst < 1.0
    table = pd.read_csv(out, index_col=0)
    assert len(table) == 50
    assert (table["Pc_over_Pfrac_rel_err"] < 0.01).all()


def test_dimensionless_accepts_case_file(cli, tmp_path):
    from hmpnm.case import case_to_toml, paper

    p = tmp_path / "mine.toml"
    p.write_text(case_to_toml(paper("S17").replace(case_id="mine")))
    res = cli("dimensionless", str(p))
    assert res.returncode == 0, res.stderr
    assert "mine" in res.stdout


def test_regime_map_png_is_sized_and_not_blank(cli, tmp_path):
    out = tmp_path / "map.png"
    res = cli("regime-map", "--out", str(out))
    assert res.returncode == 0, res.stderr
    assert_png_not_blank(out, min_w=800, min_h=600, min_ink=0.05, min_colours=50)


def test_python_m_and_version(cli):
    res = cli("--version")
    assert res.returncode == 0
    assert res.stdout.startswith("hmpnm ")


def test_run_on_a_random_pack_through_set_writes_its_pack(cli, tmp_path):
    """`hmpnm run S17 --backend contact --set network.pack=random`: the run's summary
    names the pack it ran on."""
    import json

    out = tmp_path / "r"
    res = cli(
        "run", "S17", "--backend", "contact", "--set", "network.pack=random",
        "--set", "network.n=6", "--out", str(out), "--quiet", "--no-vtk", "--no-figures",
    )  # fmt: skip
    assert res.returncode in (0, 3), res.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["inputs"]["network"]["pack"] == "random"
    assert s["network"]["pack"]["kind"] == "random" and s["network"]["grains"] == 49


def test_spring_refuses_a_random_pack_in_one_line_naming_contact(cli, tmp_path):
    out = tmp_path / "r"
    res = cli(
        "run", "S17", "--backend", "spring", "--set", "network.pack=hexagonal",
        "--set", "network.n=6", "--out", str(out), "--quiet",
    )  # fmt: skip
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "backend 'contact'" in lines[0] and "hexagonal" in lines[0]
    assert not out.exists()
