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


def _assigned(text: str, name: str):
    """The literal value a Python file assigns to ``name`` at top level."""
    import ast

    for node in ast.parse(text).body:
        if isinstance(node, ast.Assign) and ast.unparse(node.targets[0]) == name:
            return ast.literal_eval(node.value)
    raise AssertionError(f"no {name} = ...")


def _hexagonal_spec(n=3):
    from conftest import scene_of

    return scene_of(paper("S17").replace(**{"network.pack": "hexagonal", "network.n": n}))[1]


@pytest.mark.parametrize("mode", ["worker", "standalone"])
def test_hexagonal_pack_renders_per_grain_rows_matching_golden_files(mode):
    """Off the lattice both engines get one row per grain (centre, radius, support;
    LIGGGHTS also one mass per atom) and a box from the grain centres."""
    spec = _hexagonal_spec()
    extra = STANDALONE if mode == "standalone" else {"case_id": "S17"}
    text = templates.render_yade(spec, mode, **extra)
    _check_golden(f"yade_scene_S17_hex_n3_{mode}.py.golden", text)
    compile(text, "scene.py", "exec")
    grains = _assigned(text, "GRAINS")
    assert [g[:3] for g in grains] == [
        [*x, r] for x, r in zip(spec.positions.tolist(), spec.grain_radii.tolist(), strict=True)
    ]
    extra = {"case_id": "S17"}
    if mode == "standalone":
        extra.update(
            deck_name="deck.in",
            forces_file="forces.in",
            forces_note="golden-file forces",
            positions_file="positions.dump",
            standalone_steps=20000,
        )
    files = templates.render_liggghts(spec, mode, **extra)
    _check_golden(f"liggghts_deck_S17_hex_n3_{mode}.in.golden", files["deck"])
    _check_golden("liggghts_pack_S17_hex_n3.data.golden", files["data"])
    assert files["deck"].count("\nset atom ") == spec.n_particles
    assert "read_data pack.data" in files["deck"]


def test_pack_geometry_reduces_to_n_and_the_old_box_on_the_lattice():
    """What replaced n: the longer side in contact spacings is n on the lattice (and
    on the hexagonal pack, whose x side spans n spacings); the box is centres ± 3a,
    i.e. the lattice's −3a … n·spacing + 3a."""
    for n in (2, 5, 8):
        spec = _spec(n)
        geo = templates.pack_geometry(spec)
        a, s = spec.radius, geo["spacing"]
        assert geo["chains"] == n
        assert (geo["xlo"], geo["ylo"]) == (-3.0 * a, -3.0 * a)
        assert geo["xhi"] == geo["yhi"] == pytest.approx(n * s + 3.0 * a, rel=1e-15)
        assert templates.pack_geometry(_hexagonal_spec(n))["chains"] == n


def test_liggghts_deck_lifts_the_young_modulus_checks_only_where_needed():
    """LIGGGHTS 3.8 stops on Young's modulus < 5e6 or > 1e9 Pa (SI) unless told
    soft_particles / hard_particles yes; S17 (E* = 500 kPa) needs the first, S48
    (1 GPa) the second, E* = 50 MPa neither."""
    from conftest import scene_of

    for cid, changes, soft, hard in [
        ("S17", {}, True, False),
        ("S17", {"grains.effective_modulus_Pa": 5e7}, False, False),
        ("S48", {}, False, True),
    ]:
        spec = scene_of(paper(cid).replace(**{"network.n": 2, **changes}))[1]
        lines = templates.render_liggghts(spec)["deck"].splitlines()
        assert ("soft_particles yes" in lines, "hard_particles yes" in lines) == (soft, hard)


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


# --- no injection: every value reaches a DEM input typed and rendered for its target ---

PLAIN = "S17"
HOSTILE = [
    "S17\nimport os",
    'S17"""\nimport os\n"""',
    "S17'; import os; '",
    "S17\\",
    "S17\\\nimport os",
    "S17; import os",
    "$(x) ${x} $x",
    "S17 &",
    "S17 &\nshell rm -rf x",
    "shell rm -rf x",
    "\nshell rm -rf x",
    "S17\x00import os",
    "S17\u2028import os",
    "S17\u2029shell rm -rf x",
    "S17\x85shell rm -rf x",
    "S17\rimport os",
    "S17\r\nshell rm -rf x",
    "S17\x0bimport os\x0cshell rm -rf x\x1c",
    "S17 coding: utf-7 +AAo-import os",
    "S17 \ud800 \u202e",
]


def _forces():
    import numpy as np

    return np.linspace(-1.0, 1.0, 2 * _spec().n_particles).reshape(-1, 2) / 3.0


def _dem_inputs(case_id: str) -> dict[str, str]:
    """Every text hmpnm renders for the DEM engines of a 2 x 2 pack, with ``case_id``
    as the case id and the forces note."""

    from hmpnm.backends.dem.liggghts import LiggghtsBackend
    from hmpnm.backends.dem.yade import YadeBackend

    spec = _spec()
    out = {
        "yade worker": templates.render_yade(spec, "worker", case_id=case_id),
        **{
            f"liggghts worker {k}": v
            for k, v in templates.render_liggghts(spec, "worker", case_id=case_id).items()
        },
    }
    for cls in (YadeBackend, LiggghtsBackend):
        for f in cls.standalone_files(
            spec, case_id=case_id, forces=_forces(), forces_note=case_id, steps=100
        ):
            out[f"{cls.name} standalone {f.name}"] = f.text
    return out


def _py_statements(text: str) -> list:
    """The top-level statements of a Python file as python3 reads it (bytes: a coding
    declaration in a comment is honoured), the CASE_ID assignment's value aside."""
    import ast

    tree = ast.parse(text.encode("utf-8"))
    return [
        (ast.dump(node.targets[0] if _is_case_id(node) else node), node.lineno, node.end_lineno)
        for node in tree.body
    ]


def _is_case_id(node) -> bool:
    import ast

    return isinstance(node, ast.Assign) and ast.unparse(node.targets[0]) == "CASE_ID"


def _case_id_literal(text: str):
    import ast

    hits = [n.value for n in ast.parse(text.encode("utf-8")).body if _is_case_id(n)]
    assert len(hits) == 1, hits
    return ast.literal_eval(hits[0])


def _lmp_commands(text: str) -> list[str]:
    """First word of each LIGGGHTS command: lines split as the worker and LIGGGHTS
    split them, ``&`` continuations joined, comments and blank lines skipped."""
    joined, buf = [], ""
    for line in text.splitlines():
        line = line.rstrip()
        if line.endswith("&"):
            buf += line[:-1] + " "
            continue
        joined.append(buf + line)
        buf = ""
    joined.append(buf)
    return [s.split()[0] for s in (ln.strip() for ln in joined) if s and not s.startswith("#")]


@pytest.mark.parametrize("hostile", HOSTILE, ids=lambda s: repr(s)[1:-1])
def test_hostile_case_ids_and_notes_add_no_statement_or_command(hostile):
    plain, bad = _dem_inputs(PLAIN), _dem_inputs(hostile)
    assert bad.keys() == plain.keys()
    for key, text in bad.items():
        # no line break but "\n": Python's splitlines (the LIGGGHTS worker's) agrees
        assert len(text.splitlines()) == text.count("\n") == plain[key].count("\n"), key
        if key.endswith(("worker", "scene.py")):
            assert _py_statements(text) == _py_statements(plain[key]), key
            assert _case_id_literal(text) == hostile  # the id survives, exactly
            assert _case_id_literal(plain[key]) == PLAIN
        elif key.endswith(".csv"):  # forces.csv: one comment line, then the numbers
            assert text.splitlines()[1:] == plain[key].splitlines()[1:], key
            assert text.startswith("# ") and plain[key].startswith("# ")
        elif key.endswith("data"):  # the data file: a title line, then the same data
            assert text.splitlines()[1:] == plain[key].splitlines()[1:], key
        else:  # decks and forces.in
            assert _lmp_commands(text) == _lmp_commands(plain[key]), key
            for ch in "$&\"'":  # what the LIGGGHTS parser reads, even in a comment
                assert text.count(ch) == plain[key].count(ch), (key, ch)
        text.encode("utf-8")  # writable as the UTF-8 file it becomes


def test_forces_in_sets_plain_numbers():
    """forces.in holds one `set atom` per grain with the forces as plain floats."""
    text = _dem_inputs(PLAIN)["liggghts standalone forces.in"]
    rows = [ln.split() for ln in text.splitlines()[1:]]
    forces = _forces()
    assert len(rows) == len(forces)
    for k, row in enumerate(rows):
        assert row[:5] == ["set", "atom", str(k + 1), "property/atom", "fluidF"], row
        assert row[5:] == [repr(float(forces[k, 0])), repr(float(forces[k, 1]))], row


@pytest.mark.parametrize(
    ("render", "field", "value"),
    [
        ("liggghts", "forces_file", "forces in"),
        ("liggghts", "positions_file", "p.dump\nshell rm -rf x"),
        ("liggghts", "deck_name", "$x"),
        ("liggghts", "standalone_steps", float("inf")),
        ("yade", "script_name", "scene.py\nimport os"),
        ("yade", "positions_file", "p\u2028.csv"),
        ("yade", "max_steps", float("nan")),
        ("yade", "damping", object()),
        ("yade", "case_id", 17),
    ],
)
def test_values_a_target_cannot_hold_are_refused_naming_the_field(render, field, value):
    if render == "yade":
        extra = {**STANDALONE, field: value}
        call = lambda: templates.render_yade(_spec(), "standalone", **extra)  # noqa: E731
    else:
        extra = dict(
            case_id="S17", deck_name="deck.in", forces_file="forces.in",
            forces_note="n", positions_file="positions.dump", standalone_steps=10,
        )  # fmt: skip
        extra[field] = value
        call = lambda: templates.render_liggghts(_spec(), "standalone", **extra)  # noqa: E731
    with pytest.raises(BackendError, match=rf"^template \S+: {field}\b") as err:
        call()
    assert "\n" not in str(err.value)


def test_a_template_cannot_print_an_unfiltered_value():
    for target, name in (("py", "py"), ("lmp", "lmp")):
        env = templates.environment(target)
        assert env.from_string(f"{{{{ x | {name} }}}}").render(x=2) == "2"
        with pytest.raises(BackendError, match="without a py / lmp / comment filter"):
            env.from_string("{{ x }}").render(x=2)
        with pytest.raises(BackendError, match="without"):
            env.from_string("{{ x | tojson }}").render(x="a")
