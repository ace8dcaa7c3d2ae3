"""Bad input gets a clear error naming the field (dataclasses, TOML, CLI)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from hmpnm.case import (
    DemSettings,
    Fluids,
    Grains,
    Injection,
    NetworkSpec,
    RunSettings,
    case_to_toml,
    load_case,
    paper,
)
from hmpnm.errors import CaseError

GOOD_FLUIDS = {"interfacial_tension_N_per_m": 0.045, "invading_viscosity_Pa_s": 0.028}
GOOD_GRAINS = {"effective_modulus_Pa": 5e5, "confining_stress_Pa": 2.5e3}

# (constructor, kwargs, text that must appear in the message)
DATACLASS_CASES = [
    (Grains, {**GOOD_GRAINS, "radius_m": -1e-3}, "Grains.radius_m"),
    (Grains, {**GOOD_GRAINS, "radius_m": 0.0}, "Grains.radius_m"),
    (Grains, {**GOOD_GRAINS, "radius_m": math.nan}, "Grains.radius_m"),
    (Grains, {**GOOD_GRAINS, "effective_modulus_Pa": math.inf}, "Grains.effective_modulus_Pa"),
    (Grains, {**GOOD_GRAINS, "confining_stress_Pa": -5.0}, "Grains.confining_stress_Pa"),
    (Grains, {**GOOD_GRAINS, "poisson_ratio": 0.5}, "Grains.poisson_ratio"),
    (Grains, {**GOOD_GRAINS, "friction_coefficient": -0.1}, "Grains.friction_coefficient"),
    (Injection, {"rate_m3_per_s": 0.0}, "Injection.rate_m3_per_s"),
    (Injection, {"rate_m3_per_s": -1e-6}, "Injection.rate_m3_per_s"),
    (Injection, {"rate_m3_per_s": "fast"}, "Injection.rate_m3_per_s"),
    (Fluids, {**GOOD_FLUIDS, "interfacial_tension_N_per_m": 0}, "Fluids.interfacial_tension"),
    (Fluids, {**GOOD_FLUIDS, "invading_viscosity_Pa_s": math.nan}, "Fluids.invading_viscosity"),
    (Fluids, {**GOOD_FLUIDS, "contact_angle_rad": 2.0}, "Fluids.contact_angle_rad"),
    (NetworkSpec, {"disorder": 1.0}, "NetworkSpec.disorder"),
    (NetworkSpec, {"disorder": -0.1}, "NetworkSpec.disorder"),
    (NetworkSpec, {"n": 1}, "NetworkSpec.n"),
    (NetworkSpec, {"n": 10.5}, "NetworkSpec.n"),
    (NetworkSpec, {"n": True}, "NetworkSpec.n"),
    (NetworkSpec, {"domain": "half"}, "NetworkSpec.domain"),
    (NetworkSpec, {"domain": "full", "n": 10}, "NetworkSpec.n"),
    (NetworkSpec, {"seed": -3}, "NetworkSpec.seed"),
    (RunSettings, {"backend": "abaqus"}, "RunSettings.backend"),
    (RunSettings, {"flow_mode": "turbulent"}, "RunSettings.flow_mode"),
    (RunSettings, {"coupling_every": 0}, "RunSettings.coupling_every"),
    (RunSettings, {"coupling_pressure_tol_Pa": -1.0}, "RunSettings.coupling_pressure_tol_Pa"),
    (DemSettings, {"timestep_safety": 15.0}, "DemSettings.timestep_safety"),
    (DemSettings, {"unbalanced_tol": 0.0}, "DemSettings.unbalanced_tol"),
]


@pytest.mark.parametrize(("cls", "kwargs", "needle"), DATACLASS_CASES)
def test_dataclass_rejects_bad_value_naming_field(cls, kwargs, needle):
    with pytest.raises(CaseError) as info:
        cls(**kwargs)
    msg = str(info.value)
    assert needle in msg
    assert "\n" not in msg


def test_range_is_stated_in_message():
    with pytest.raises(CaseError, match=r"allowed range is \[0, 1\)"):
        NetworkSpec(disorder=1.5)
    with pytest.raises(CaseError, match=r"allowed range is \[1e-06, 1\] m"):
        Grains(**{**GOOD_GRAINS, "radius_m": -1.0})
    with pytest.raises(CaseError, match=r"Grains.radius_m = 1e-100"):  # once a ZeroDivisionError
        Grains(**{**GOOD_GRAINS, "radius_m": 1e-100})


def test_keyword_only_and_frozen():
    with pytest.raises(TypeError):
        Injection(1e-6)  # type: ignore[misc]
    inj = Injection(rate_m3_per_s=1e-6)
    with pytest.raises(AttributeError):
        inj.rate_m3_per_s = 2.0  # type: ignore[misc]


def test_case_replace_validates_and_names_field():
    case = paper("S17")
    with pytest.raises(CaseError, match=r"Grains\.effective_modulus_Pa"):
        case.replace(**{"grains.effective_modulus_Pa": -1.0})
    with pytest.raises(CaseError, match=r"Grains\.youngs"):
        case.replace(**{"grains.youngs": 1.0})
    changed = case.replace(**{"grains.effective_modulus_Pa": 1e6})
    assert changed.grains.effective_modulus_Pa == 1e6
    assert case.input_hash() != changed.input_hash()


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "c.toml"
    p.write_text(text)
    return p


GOOD_TOML = case_to_toml(paper("S17"))


def test_toml_roundtrip_reproduces_case(tmp_path):
    case = load_case(_write(tmp_path, GOOD_TOML))
    assert case == paper("S17")


TOML_CASES = [
    # (edit applied to the good file, text that must appear in the message)
    (lambda t: t.replace("radius_mm = 1.0", "radius_mm = -1.0"), "radius_mm = -1.0"),
    (lambda t: t.replace("rate_m3_per_s = 1e-06\n", ""), "missing required key 'rate_m3_per_s'"),
    (lambda t: t.replace("rate_m3_per_s = 1e-06", 'rate_m3_per_s = "lots"'), "rate_m3_per_s"),
    (lambda t: t.replace("n = 50", 'n = "fifty"'), "[network] n = 'fifty'"),
    (lambda t: t.replace("radius_mm = 1.0", "radius_mm = 1.0\nradius_inch = 1.0"), "radius_inch"),
    (lambda t: t.replace("radius_mm = 1.0", "radius_mm = 1.0\nradius_m = 0.001"), "radius_m"),
    (lambda t: t.replace("[injection]", "[injektion]"), "injektion"),
    (lambda t: t.replace('backend = "contact"', 'backend = "fem"'), "backend = 'fem'"),
    (lambda t: t.replace("[grains]", "grains = 3\n[grainz]"), "grains"),
    (lambda t: t.replace("disorder = 0.3", "disorder = 1.3"), "disorder = 1.3"),
    (lambda t: t + "\ncolour = 'red'\n", "colour"),
    (
        lambda t: t.replace("effective_modulus_kPa = 500.0", "effective_modulus_kPa = true"),
        "effective_modulus_kPa",
    ),
    # the value shown whole (it was "n = {'a': 1}: 1}: must be an integer")
    (lambda t: t.replace("n = 50", "n = {a=1}"), "[network] n = {'a': 1}: must be an integer"),
    # NaN against the range in the unit it was given in (it said "(0, 10] N_per_m")
    (
        lambda t: t.replace(
            "interfacial_tension_mN_per_m = 45.0", "interfacial_tension_mN_per_m = nan"
        ),
        "interfacial_tension_mN_per_m = nan: must be a number in (0, 10000] mN_per_m",
    ),
]


@pytest.mark.parametrize(("edit", "needle"), TOML_CASES)
def test_toml_loader_rejects_bad_file_naming_key(tmp_path, edit, needle):
    text = edit(GOOD_TOML)
    assert text != GOOD_TOML
    with pytest.raises(CaseError) as info:
        load_case(_write(tmp_path, text))
    assert needle in str(info.value)


@pytest.mark.parametrize(
    ("key", "value", "needle"),
    [
        (
            "fluids.interfacial_tension_mN_per_m",
            math.nan,
            "must be a number in (0, 10000] mN_per_m",
        ),
        ("fluids.interfacial_tension_mN_per_m", -1.0, "allowed range is (0, 10000] mN_per_m"),
        ("grains.radius_mm", 5000.0, "allowed range is [0.001, 1000] mm"),
    ],
)
def test_set_in_another_unit_is_refused_against_the_range_in_that_unit(key, value, needle):
    from hmpnm.case import apply_keys

    with pytest.raises(CaseError) as info:
        apply_keys(paper("S17"), {key: value}, "--set")
    assert str(info.value) == f"--set: {key} = {value!r}: {needle}"


def test_toml_missing_section(tmp_path):
    text = GOOD_TOML.split("[grains]")[0]
    with pytest.raises(CaseError, match=r"missing required table \[grains\]"):
        load_case(_write(tmp_path, text))


def test_toml_corrupt_file(tmp_path):
    with pytest.raises(CaseError, match="not valid TOML"):
        load_case(_write(tmp_path, "[fluids\ninterfacial = "))
    p = tmp_path / "bin.toml"
    p.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(CaseError, match="not a UTF-8"):
        load_case(p)
    with pytest.raises(CaseError, match="no such case file"):
        load_case(tmp_path / "absent.toml")


def test_toml_paper_units_convert_to_si(tmp_path):
    case = load_case(_write(tmp_path, GOOD_TOML))
    assert case.fluids.interfacial_tension_N_per_m == pytest.approx(0.045, rel=1e-12)
    assert case.fluids.invading_viscosity_Pa_s == pytest.approx(0.028, rel=1e-12)
    assert case.grains.effective_modulus_Pa == pytest.approx(5e5, rel=1e-12)
    assert case.grains.confining_stress_Pa == pytest.approx(2.5e3, rel=1e-12)
    assert case.grains.radius_m == pytest.approx(1e-3, rel=1e-12)


CLI_CASES = [
    (["dimensionless", "S51"], "S51"),
    (["dimensionless", "nonexistent.toml"], "nonexistent.toml"),
    (["regime-map"], "--out"),
    (["regime-map", "--out", "x.png", "--stiffness", "soft"], "--stiffness"),
    (["frobnicate"], "frobnicate"),
    (["dimensionless", "BAD_TOML"], "radius_mm"),
]


@pytest.mark.parametrize(("argv", "needle"), CLI_CASES)
def test_cli_bad_input_exits_2_with_one_line(tmp_path, cli, argv, needle):
    bad = tmp_path / "bad.toml"
    bad.write_text(GOOD_TOML.replace("radius_mm = 1.0", "radius_mm = 0"))
    argv = [str(bad) if a == "BAD_TOML" else a for a in argv]
    res = cli(*argv, cwd=tmp_path)
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert needle in lines[0]
    assert "Traceback" not in res.stderr
    assert not (tmp_path / "x.png").exists()


@pytest.mark.parametrize("name", ["rigid", "spring", "contact", "yade", "liggghts"])
def test_backend_refuses_an_option_it_does_not_read_naming_it(name):
    """A misspelt backend option (``precision`` for contact's ``newton_precision``)
    is one line naming it and the allowed ones, not silently ignored."""
    from hmpnm.backends import get
    from hmpnm.errors import BackendError

    cls = get(name)
    with pytest.raises(BackendError) as info:
        cls(precision="single")
    msg = str(info.value)
    assert f"{name}: unknown option 'precision'" in msg and "\n" not in msg
    for known in sorted(cls.option_names):
        assert known in msg
    cls(**{k: v for k, v in [("tol", 1e-6)] if k in cls.option_names}).close()


def test_run_options_go_to_the_backend_that_reads_them_and_a_misspelt_one_is_refused():
    """A run's, sweep's or comparison's backend options may be meant for several
    backends: each gets its share; an option no backend declares is one line."""
    from hmpnm.backends import get, options_for
    from hmpnm.errors import BackendError

    opts = {"tol": 1e-8, "factorization": "superlu"}
    assert options_for(get("spring"), opts) == {"tol": 1e-8}
    assert options_for(get("contact"), opts) == opts
    assert options_for(get("rigid"), opts) == {}
    with pytest.raises(BackendError) as info:
        options_for(get("spring"), {"precision": "single"})
    msg = str(info.value)
    assert "unknown option 'precision': no backend reads it" in msg and "\n" not in msg


def _undeclared_backend():
    from hmpnm.backends import Backend

    class Undeclared(Backend):  # a plugin that reads options it does not name
        name = "undeclared-test"

        def build(self, spec): ...
        def apply_forces(self, forces): ...
        def solve(self): ...
        def positions(self): ...

    return Undeclared


_Undeclared = _undeclared_backend()
_Undeclared.__qualname__ = "_Undeclared"  # importable as test_bad_input:_Undeclared


def test_options_for_defers_to_an_undeclaring_plugin_and_skips_a_broken_one(monkeypatch):
    """A registered backend that does not declare its options may read any name: none
    is refused then; a plugin that fails to load declares nothing and stops nothing."""
    from hmpnm import registry
    from hmpnm.backends import get, options_for, register
    from hmpnm.errors import BackendError

    monkeypatch.setattr(registry, "_REGISTERED", dict(registry._REGISTERED))
    register("broken-test", "no_such_module_here:X")
    assert options_for(get("spring"), {"tol": 1e-9}) == {"tol": 1e-9}
    with pytest.raises(BackendError, match="no backend reads it"):
        options_for(get("spring"), {"plug_opt": 1})

    register("undeclared-test", _Undeclared)
    assert options_for(get("spring"), {"plug_opt": 1, "tol": 1e-9}) == {"tol": 1e-9}
    assert options_for(_Undeclared, {"plug_opt": 1}) == {"plug_opt": 1}


def test_sweep_with_a_misspelt_backend_option_writes_nothing(tmp_path):
    from hmpnm.case import paper
    from hmpnm.errors import BackendError
    from hmpnm.jobs.sweep import sweep

    case = paper("S17").replace(**{"network.n": 8})
    out = tmp_path / "s"
    with pytest.raises(BackendError) as info:
        sweep([case], out, executor="serial", backend_options={"precison": "single"})
    assert "unknown option 'precison'" in str(info.value) and "\n" not in str(info.value)
    assert not out.exists()


# Found by scripts/bad_inputs.py: each refusal names the option the user typed.
OPTION_CASES = [
    # a seed past the schema's range was refused later as "NetworkSpec.seed = ..."
    (["run", "S17", f"--seeds={10**30}"], "argument --seeds"),
    (["sweep", "S17", f"--seeds=0,{2**63}"], "argument --seeds"),
    # "render: backend 'nan' has no DEM input" named no option
    (["render", "S17", "--backend=nan"], "argument --backend: 'nan'"),
    (["render", "S17", "--backend=spring"], "argument --backend: 'spring'"),
    # "compare: unknown backend '[1'" named no option and showed a piece of the value
    (["compare", "S17", "--backends=[1, 2]"], "argument --backends: '[1, 2]'"),
    # a repeated backend ran twice and showed one row
    (["compare", "S17", "--backends=spring,spring"], "spring named twice"),
    # a backend outside the registry is the option's error, not RunSettings.backend's
    (["run", "S17", "--backend=abaqus"], "argument --backend: 'abaqus'"),
    (["sweep", "S17", "--backend=abaqus"], "argument --backend: 'abaqus'"),
    (["reproduce", "--backend=abaqus"], "argument --backend: 'abaqus'"),
]


@pytest.mark.parametrize(("argv", "needle"), OPTION_CASES)
def test_option_refusal_names_the_option_and_writes_nothing(
    tmp_path, capsys, monkeypatch, argv, needle
):
    from hmpnm.cli import main

    monkeypatch.chdir(tmp_path)
    code = main([*argv, "--out", str(tmp_path / "out")])
    lines = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(lines) == 1 and needle in lines[0], lines
    assert list(tmp_path.iterdir()) == []


def test_seed_list_admits_the_schema_s_largest_seed():
    from hmpnm.cli.options import seed_list

    assert seed_list(f"{2**63 - 1}") == [2**63 - 1]
    assert seed_list("0-2") == [0, 1, 2]


def test_backend_list_keeps_distinct_names_in_order():
    from hmpnm.cli.options import backend_list

    assert backend_list("spring, rigid") == "spring,rigid"


@pytest.mark.parametrize("name", ["a\nb", "a\rb", "a\u2028b", "tab\there"])
def test_a_refusal_quoting_a_name_with_a_line_break_stays_one_line(
    tmp_path, capsys, monkeypatch, name
):
    """Found by tests/test_property_outputs.py: an --out file named 'a\\rb' made the
    refusal two lines ("--out a" and "b: exists and is not a folder")."""
    from hmpnm.cli import main

    monkeypatch.chdir(tmp_path)
    (tmp_path / name).write_text("a user's file\n")
    code = main(["run", "S17", f"--out={name}"])
    err = capsys.readouterr().err
    assert code == 2
    assert len(err.splitlines()) == 1, err
    assert "exists and is not a folder" in err
    assert repr(name)[1:-1] in err  # the name shown with its escapes
    code = main(["run", f"{name}.toml"])
    err = capsys.readouterr().err
    assert code == 2 and len(err.splitlines()) == 1, err
    assert [p.name for p in tmp_path.iterdir()] == [name]


@pytest.mark.parametrize("command", ["run", "render", "compare", "dimensionless", "sweep"])
def test_an_empty_case_argument_is_refused_as_such(tmp_path, capsys, monkeypatch, command):
    """Found by scripts/bad_inputs.py: an empty CASE was read as the file '.' ("hmpnm:
    error: .: not a regular file")."""
    from hmpnm.cli import main

    monkeypatch.chdir(tmp_path)
    code = main([command, "--", ""])
    lines = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(lines) == 1 and "case '': empty" in lines[0], lines
    assert list(tmp_path.iterdir()) == []
