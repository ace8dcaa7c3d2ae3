"""What decides a run's result, as summary.json records it and hashes it: the case
(with its [run] overrides) and the options passed beside it.  Two runs with the same
``input_hash`` give the same result; a sweep row's hash is the same one."""

from __future__ import annotations

import hashlib
import json
import numbers
import os
from collections.abc import Mapping
from typing import Any

from ..backends import get as get_backend
from ..backends import options_for
from ..case import Case

#: run() keywords that change a result and are passed beside the case, with
#: :func:`hmpnm.run`'s defaults.  (The [run] settings are written into the case,
#: so its own hash covers them.)  conductance_tol lets the flow keep conductances
#: that drifted less than it; refine_coupling halves a too-coarse coupling interval;
#: backend_options are the mechanics solver's; save_every chooses the steps kept as
#: snapshots (the fields and the VTK series are read from them).
RESULT_DEFAULTS: dict[str, Any] = {
    "conductance_tol": 0.0,
    "refine_coupling": True,
    "backend_options": None,
    "save_every": None,
}
RESULT_OPTIONS = tuple(RESULT_DEFAULTS)
#: run() keywords left out of the hash, and why.
EXCLUDED_OPTIONS = {
    "progress": "a callback that only watches the run (the sweep reports its own progress)",
    "out": "where a run writes its files, not what it computes (the sweep sets run folders)",
    "overwrite": "whether a run may replace an earlier output folder, not what it computes",
    "track_peak_pressure": "keeps every pore's peak pressure beside the result, changes none",
    "ready": "a callback before the first event (the CLI waits there for its compile child)",
}


def canonical(value: Any) -> Any:
    """``value`` as plain JSON, equal for equal options (1 and 1.0 alike)."""
    if isinstance(value, Mapping):
        return {str(k): canonical(v) for k, v in sorted(value.items(), key=lambda kv: str(kv[0]))}
    if isinstance(value, list | tuple):
        return [canonical(v) for v in value]
    if value is None or isinstance(value, str | bool):
        return value
    if type(value).__name__ == "bool_":  # numpy's bool
        return bool(value)
    if isinstance(value, numbers.Real):
        return float(value)
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    return repr(value)


def result_options(case: Case, run_options: Mapping[str, Any]) -> dict[str, Any]:
    """The result-changing options of ``run_options``, each given or at its default,
    in canonical form; None and {} backend options alike.  For a case of fixed
    fidelity the backend options are the share its backend reads, with the defaults
    this install decides filled in (the contact backend's factorization); an
    ``auto`` case keeps them as given (its backend is chosen later)."""
    opts = {k: run_options.get(k, d) for k, d in RESULT_DEFAULTS.items()}
    given = opts["backend_options"] or {}
    if case.run.fidelity == "fixed":
        cls = get_backend(case.run.backend)
        given = cls.resolved_options(options_for(cls, given))
    opts["backend_options"] = given
    return canonical(opts)


def input_hash(case: Case, run_options: Mapping[str, Any]) -> str:
    """A short hash of ``case`` (:meth:`Case.input_hash`) and the result-changing
    options beside it (:func:`result_options`)."""
    data = {"case": case.input_hash(), "options": result_options(case, run_options)}
    text = json.dumps(data, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def record(case: Case, run_options: Mapping[str, Any]) -> dict[str, Any]:
    """summary.json's provenance: ``input_hash`` (case and options), ``case_hash``
    (the case alone) and ``run_options`` (the options the hash covers)."""
    return {
        "input_hash": input_hash(case, run_options),
        "case_hash": case.input_hash(),
        "run_options": result_options(case, run_options),
    }
