"""``render``: a case's standalone DEM input (script or deck and the fluid forces it
applies), written by the DEM backend that owns the template."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..backends import get as get_backend
from ..backends import names as backend_names
from ..backends.base import Backend, pack_spec
from ..case import Case, resolve
from ..errors import CaseError
from ..io.atomic import write_text
from ..io.outdir import holding, replacing
from ..network import from_case
from .run import run


def fluid_forces_at(case: Case, event: int | None = None) -> tuple[np.ndarray, str]:
    """Fluid forces on the grains (N, (Nq, 2)) of ``case`` run on the spring backend
    (contact off the square lattice) to filling event ``event`` (None: to
    breakthrough), and a note saying so."""
    mech = "spring" if case.network.pack == "square" else "contact"
    result = run(case, backend=mech, max_events=event)
    net = result.network
    p = result.outcome.final.pressure
    forces = (net.force_map @ p).reshape(2, -1).T
    last = result.summary["events"]
    note = (
        f"the pore pressures of {case.case_id} at filling event {last}"
        + (" (breakthrough)" if result.summary["breakthrough"] else "")
        + f", computed by hmpnm on the {mech} backend"
    )
    return forces, note


def renderable_backends() -> list[str]:
    """The registered backends that write a standalone input."""
    return sorted(n for n in backend_names() if _has_standalone(get_backend(n)))


def _has_standalone(cls: type[Backend]) -> bool:
    return cls.standalone_files.__func__ is not Backend.standalone_files.__func__


def render(
    case: Case | str | Path,
    backend: str = "yade",
    out: str | Path = "dem_input",
    event: int | None = None,
    standalone_steps: int = 20000,
    overwrite: bool = False,
) -> dict[str, Path]:
    """Write the standalone DEM input of ``case`` for ``backend`` into ``out``: the
    script or deck, and the fluid forces it applies (those of the spring run at
    ``event``, default breakthrough).  ``out`` must be new, empty, or an earlier
    render output (replaced only with ``overwrite``); the files appear together.
    Returns the written paths by role."""
    case = resolve(case)
    cls = get_backend(backend) if backend in backend_names() else None
    if cls is None or not _has_standalone(cls):
        known = ", ".join(renderable_backends())
        raise CaseError(f"render: backend {backend!r} has no DEM input; known: {known}")
    with holding(out, "render", overwrite=overwrite):
        network = from_case(case)
        spec = pack_spec(network, case)
        forces, note = fluid_forces_at(case, event)
        files = cls.standalone_files(
            spec, case_id=case.case_id, forces=forces, forces_note=note, steps=standalone_steps
        )
        out = Path(out)
        with replacing(out, "render", overwrite=overwrite) as tmp:
            for f in files:
                write_text(tmp / f.name, f.text)
        return {f.role: out / f.name for f in files}
