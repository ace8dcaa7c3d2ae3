"""Case files: TOML case files (any unit suffix, converted to SI here, once),
``section.key`` changes (``--set``, grid points), and TOML written back.
"""

from __future__ import annotations

import dataclasses
import math
import stat
import tomllib
from pathlib import Path
from typing import Any

from ..errors import CaseError
from .schema import CASE_ID, CASE_ID_RULE, SECTIONS, Case
from .units import UNIT_ALTERNATIVES, si_suffix, split_key

_REQUIRED_SECTIONS = ("fluids", "injection", "grains")


def case_from_dict(data: dict[str, Any], source: str = "case") -> Case:
    """Build a Case from the dict a TOML case file parses to.

    Keys may carry any unit suffix of :data:`hmpnm.units.UNIT_ALTERNATIVES`
    (``radius_mm``); they are converted to SI.  Unknown keys, missing required
    keys and wrong types are errors naming the key.
    """
    if not isinstance(data, dict):
        raise CaseError(f"{source}: a case must be a table of keys")
    top: dict[str, Any] = {}
    for key, value in data.items():
        if key in SECTIONS:
            if not isinstance(value, dict):
                raise CaseError(f"{source}: [{key}] must be a table")
            top[key] = _section_from_dict(SECTIONS[key], value, f"{source}: [{key}]")
        elif key in ("id", "case_id"):
            top["case_id"] = value
        elif key == "description":
            top["description"] = value
        else:
            known = ", ".join(["id", "description", *(f"[{s}]" for s in SECTIONS)])
            raise CaseError(f"{source}: unknown key {key!r} (known: {known})")
    for section in _REQUIRED_SECTIONS:
        if section not in top:
            raise CaseError(f"{source}: missing required table [{section}]")
    try:
        return Case(**top)
    except TypeError as exc:  # pragma: no cover - guarded by the checks above
        raise CaseError(f"{source}: {exc}") from None


def _section_from_dict(cls: type, raw: dict[str, Any], where: str) -> Any:
    fields = {f.name: f for f in dataclasses.fields(cls)}
    values: dict[str, Any] = {}
    given_as: dict[str, str] = {}
    for key, value in raw.items():
        name, factor = _match_field(key, fields)
        if name is None:
            allowed = sorted(_accepted_keys(fields))
            raise CaseError(f"{where} unknown key {key!r} (known: {', '.join(allowed)})")
        if name in values:
            raise CaseError(f"{where} {key!r} and {given_as[name]!r} give the same quantity")
        if factor != 1.0:
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise CaseError(f"{where} {key} = {value!r}: must be a number")
            value = value * factor
        values[name] = value
        given_as[name] = key
    for name, f in fields.items():
        required = f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
        if required and name not in values:
            raise CaseError(f"{where} missing required key {name!r}")
    try:
        return cls(**values)
    except CaseError as exc:
        # Name the key as the file gave it, keep the range from the dataclass check.
        msg = str(exc)
        owner_prefix = f"{cls.__name__}."
        for name, key in given_as.items():
            if msg.startswith(owner_prefix + name + " "):
                shown = raw[key]
                # (the last ": ": the value shown before it may hold one, {'a': 1})
                rest = msg.rsplit(": ", 1)[1] if ": " in msg else msg
                if "range" in fields[name].metadata and key != name:
                    rest = _range_in_unit(fields[name], key, rest)
                raise CaseError(f"{where} {key} = {shown!r}: {rest}") from None
        raise CaseError(f"{where} {msg}") from None


def _range_in_unit(f: dataclasses.Field, key: str, rest: str) -> str:
    """The allowed range of SI field ``f`` in the unit the file's ``key`` gave it in."""
    _, factor = _match_field(key, {f.name: f})
    si = si_suffix(f.name)
    unit = key[len(f.name) - len(si or "") :] if si else ""
    lo, hi, lo_open, hi_open = f.metadata["range"]

    def show(v: float) -> str:
        return f"{round(v / factor, 10):g}"

    rng = f"{'(' if lo_open else '['}{show(lo)}, {show(hi)}{')' if hi_open else ']'}"
    if "allowed range" in rest:
        return f"allowed range is {rng} {unit}"
    if rest.startswith("must be a number in"):  # NaN
        return f"must be a number in {rng} {unit}"
    return rest


def _match_field(key: str, fields: dict[str, Any]) -> tuple[str | None, float]:
    if key in fields:
        return key, 1.0
    for name in fields:
        si = si_suffix(name)
        if si is None:
            continue
        base = name[: -len(si) - 1]
        hit = split_key(key, si)
        if hit is not None and hit[0] == base:
            return name, hit[1]
    return None, 1.0


def _accepted_keys(fields: dict[str, Any]) -> list[str]:
    keys = []
    for name in fields:
        si = si_suffix(name)
        if si is None:
            keys.append(name)
        else:
            base = name[: -len(si) - 1]
            keys.extend(f"{base}_{unit}" for unit in UNIT_ALTERNATIVES[si])
    return keys


#: A case or grid file is a few hundred bytes; this bounds the read.
MAX_FILE_BYTES = 2**20


def read_toml(path: str | Path, what: str = "case file") -> dict[str, Any]:
    """The parsed TOML file at ``path``; a missing, unreadable or malformed file is a
    one-line CaseError naming it (``what`` says what it should have been)."""
    path = Path(path)
    try:
        if not stat.S_ISREG(path.stat().st_mode):  # a FIFO would hang, /dev/zero never end
            raise CaseError(f"{path}: not a regular file; a {what} is a TOML file")
        with path.open("rb") as fh:
            text = fh.read(MAX_FILE_BYTES + 1)
    except FileNotFoundError:
        raise CaseError(f"{path}: no such {what}") from None
    except OSError as exc:
        raise CaseError(f"{path}: cannot read {what} ({exc.strerror})") from None
    if len(text) > MAX_FILE_BYTES:
        raise CaseError(f"{path}: over {MAX_FILE_BYTES // 2**20} MiB; a {what} is short TOML")
    try:
        return tomllib.loads(text.decode("utf-8"))
    except UnicodeDecodeError:
        raise CaseError(f"{path}: not a UTF-8 text file") from None
    except tomllib.TOMLDecodeError as exc:
        raise CaseError(f"{path}: not valid TOML ({exc})") from None


def case_from_file_data(data: dict[str, Any], path: str | Path) -> Case:
    """The Case of a parsed case file; without an id it takes the file's name."""
    path = Path(path)
    case = case_from_dict(data, source=str(path))
    if case.case_id == "custom":
        if not CASE_ID.fullmatch(path.stem):
            raise CaseError(
                f"{path}: the file gives no id and its name is not one ({CASE_ID_RULE}); "
                'add id = "..."'
            )
        case = case.replace(case_id=path.stem)
    return case


def load_case(path: str | Path) -> Case:
    """Read a TOML case file (units as stated in its keys) into an SI Case."""
    return case_from_file_data(read_toml(path), path)


_PAPER_UNITS = {
    "interfacial_tension_N_per_m": ("interfacial_tension_mN_per_m", 1e3),
    "invading_viscosity_Pa_s": ("invading_viscosity_mPa_s", 1e3),
    "defending_viscosity_Pa_s": ("defending_viscosity_mPa_s", 1e3),
    "contact_angle_rad": ("contact_angle_deg", 180.0 / math.pi),
    "radius_m": ("radius_mm", 1e3),
    "effective_modulus_Pa": ("effective_modulus_kPa", 1e-3),
    "confining_stress_Pa": ("confining_stress_kPa", 1e-3),
}


def case_to_toml(case: Case) -> str:
    """A TOML case file for ``case``, in the paper's units where it has them."""
    lines = [
        "# hmpnm case file: each key's suffix states its unit.",
        f"id = {_toml_value(case.case_id)}",
    ]
    if case.description:
        lines.append(f"description = {_toml_value(case.description)}")
    for section in SECTIONS:
        lines.append("")
        lines.append(f"[{section}]")
        for f in dataclasses.fields(getattr(case, section)):
            value = getattr(getattr(case, section), f.name)
            if value is None:
                continue
            key = f.name
            if key in _PAPER_UNITS:
                key, factor = _PAPER_UNITS[key]
                value = _round_sig(value * factor)
            lines.append(f"{key} = {_toml_value(value)}")
    return "\n".join(lines) + "\n"


def _round_sig(x: float, digits: int = 12) -> float:
    if x == 0 or not math.isfinite(x):
        return x
    return float(f"{x:.{digits}g}")


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        text = repr(value)
        return text if ("." in text or "e" in text or "inf" in text) else text + ".0"
    if isinstance(value, str):
        escaped = value.replace("\\", "\\\\").replace('"', '\\"')
        return f'"{escaped}"'
    raise TypeError(f"cannot write {value!r} to TOML")


def apply_keys(case: Case, changes: dict[str, Any], where: str = "changes") -> Case:
    """``case`` with "section.key" changes, keys in any unit a case file accepts."""
    replaced: dict[str, Any] = {}
    given: dict[str, tuple[str, Any, dataclasses.Field]] = {}  # SI key → as given
    for key, value in changes.items():
        if "." not in key:
            raise CaseError(f"{where}: key {key!r} must be 'section.key'")
        section, name = key.split(".", 1)
        if section not in SECTIONS:
            raise CaseError(f"{where}: unknown section {section!r} in {key!r}")
        fields = {f.name: f for f in dataclasses.fields(SECTIONS[section])}
        target, factor = _match_field(name, fields)
        if target is None:
            raise CaseError(f"{where}: unknown key {key!r}")
        if factor != 1.0:
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise CaseError(f"{where}: {key} = {value!r}: must be a number")
            given[f"{SECTIONS[section].__name__}.{target}"] = (key, value, fields[target])
            value = value * factor
        replaced[f"{section}.{target}"] = value
    try:
        return case.replace(**replaced)
    except CaseError as exc:
        # A value given in another unit is refused against the range in that unit.
        msg = str(exc)
        for si, (key, value, f) in given.items():
            if msg.startswith(si + " ") and "range" in f.metadata:
                rest = _range_in_unit(f, key.split(".", 1)[1], msg.rsplit(": ", 1)[1])
                raise CaseError(f"{where}: {key} = {value!r}: {rest}") from None
        raise
