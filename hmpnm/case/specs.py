"""Lists of cases from what a user names: shipped ids, case files, grid specs."""

from __future__ import annotations

import math
from collections.abc import Sequence
from itertools import product
from pathlib import Path
from typing import Any

from ..errors import CaseError
from .files import apply_keys, case_from_file_data, load_case, read_toml
from .paper import paper, paper_ids, resolve
from .schema import Case

#: The most cases a grid spec may make (checked before any is built).
MAX_GRID_CASES = 10_000


def grid_cases(spec: str | Path | dict) -> list[tuple[Case, dict[str, Any]]]:
    """The cases of a grid spec: a base case and the cartesian product of values.

    A grid spec is TOML::

        base = "S17"             # a shipped case id or a case file (relative to the spec)
        id = "E-sweep"           # prefix of the case ids (default: the base's id)
        [set]                    # fixed changes, "section.key" with any unit suffix
        "network.n" = 20
        [grid]                   # one list per swept key
        "grains.effective_modulus_kPa" = [500, 5000, 50000]
        "network.seed" = [0, 1, 2]

    Returns (case, {key: value}) pairs; ids are ``<prefix>-g<NNN>``.
    """
    if isinstance(spec, dict):
        return _grid_from_data(spec, "grid", Path.cwd())
    path = Path(spec)
    return _grid_from_data(read_toml(path, "grid file"), str(path), path.parent)


def _grid_from_data(
    data: dict[str, Any], where: str, root: Path
) -> list[tuple[Case, dict[str, Any]]]:
    unknown = set(data) - {"base", "id", "set", "grid", "description"}
    if unknown:
        raise CaseError(f"{where}: unknown key(s) {sorted(unknown)} (known: base, id, set, grid)")
    if "base" not in data:
        raise CaseError(f"{where}: missing required key 'base'")
    base_ref = str(data["base"])
    base_path = root / base_ref
    base = load_case(base_path) if base_path.suffix == ".toml" else resolve(base_ref)
    grid = data.get("grid", {})
    if not isinstance(grid, dict) or not grid:
        raise CaseError(f"{where}: [grid] must list at least one key = [values]")
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            raise CaseError(f"{where}: [grid] {key} must be a non-empty list")
    size = math.prod(len(v) for v in grid.values())
    if size > MAX_GRID_CASES:
        raise CaseError(
            f"{where}: [grid] makes {size} cases; at most {MAX_GRID_CASES} (split the grid)"
        )
    prefix = str(data.get("id", base.case_id))
    fixed = data.get("set", {})
    if not isinstance(fixed, dict):
        raise CaseError(f'{where}: [set] must be a table of "section.key" = value')
    base = apply_keys(base, fixed, f"{where}: [set]")
    keys = list(grid)
    out = []
    for n, values in enumerate(product(*(grid[k] for k in keys))):
        point = dict(zip(keys, values, strict=True))
        case = apply_keys(base, point, f"{where}: [grid]").replace(case_id=f"{prefix}-g{n:03d}")
        out.append((case, point))
    return out


def collect_cases(specs: Sequence[str]) -> list[tuple[Case, dict[str, Any]]]:
    """Cases from CLI words: shipped ids, case files, grid specs (a TOML with [grid]);
    no words means the paper's S1–S50."""
    if not specs:
        return [(paper(i), {}) for i in paper_ids()]
    out: list[tuple[Case, dict[str, Any]]] = []
    for spec in specs:
        path = Path(spec)
        if path.suffix == ".toml" and path.exists():
            data = read_toml(path)
            if "grid" in data:
                out.extend(_grid_from_data(data, str(path), path.parent))
            else:
                out.append((case_from_file_data(data, path), {}))
        else:
            out.append((resolve(spec), {}))
    ids = [c.case_id for c, _ in out]
    dupes = sorted({i for i in ids if ids.count(i) > 1})
    if dupes:
        raise CaseError(f"sweep: case ids must be unique; repeated: {', '.join(dupes)}")
    return out


def on_seed(case: Case, seed: int) -> Case:
    """``case`` on network seed ``seed``, id ``CASE-sK``: the throat radii's seed, and on
    a random pack its pack's seed too (a seed ensemble of random packs)."""
    changes: dict[str, Any] = {"network.seed": seed, "case_id": f"{case.case_id}-s{seed}"}
    if case.network.pack == "random":
        changes["network.pack_seed"] = seed
    return case.replace(**changes)
