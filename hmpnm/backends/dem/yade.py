"""Backend "yade": the grain pack in YADE (Debian's python3-yade), run as a worker.

YADE's Python module loads only in Debian's own /usr/bin/python3, so the pack
lives in a long-lived worker process of that interpreter, spoken to over its
stdin/stdout pipes (:mod:`hmpnm.backends.dem._pipe`): never a network socket,
never the ``yade`` launcher (which listens on TCP 9000 and 21000).  The
worker builds the scene from dem_templates/yade_scene.py.j2 once; every
coupling step sends the fluid forces, relaxes to quasi-static equilibrium and
returns the grain positions (:class:`~hmpnm.backends.dem.client.DemBackend`).

Interpreter: ``HMPNM_YADE_PYTHON`` or /usr/bin/python3; module folder:
``HMPNM_YADE_PY_DIR`` or the first /usr/lib/*/yade*/py holding yade.
"""

from __future__ import annotations

import glob
import io
import os
from pathlib import Path
from typing import Any

import numpy as np

from ..base import FloatArray, InputFile, PackSpec
from ._pipe import PipeWorker
from .client import DemBackend

WORKER = Path(__file__).with_name("yade_worker.py")


def yade_python() -> str:
    return os.environ.get("HMPNM_YADE_PYTHON", "/usr/bin/python3")


def yade_py_dir() -> str | None:
    """The folder holding Debian's yade module (its dist-packages link is dangling)."""
    env = os.environ.get("HMPNM_YADE_PY_DIR")
    if env:
        return env
    hits = sorted(glob.glob("/usr/lib/*/yade*/py/yade/__init__.py"))
    return str(Path(hits[0]).parent.parent) if hits else None


class YadeBackend(DemBackend):
    """DEM grain pack in YADE: Hertz–Mindlin contacts, friction, full geometry.

    Options: ``start_timeout`` (s, default 120).  Numerics come from the
    case's [dem] settings (time-step safety, tolerances, damping, steps,
    timeout per exchange).
    """

    name = "yade"
    option_names = frozenset({"start_timeout"})

    @classmethod
    def available(cls) -> bool:
        return yade_py_dir() is not None and os.path.exists(yade_python())

    @classmethod
    def unavailable_reason(cls) -> str:
        if not os.path.exists(yade_python()):
            return f"no interpreter at {yade_python()} (set HMPNM_YADE_PYTHON)"
        return "Debian's python3-yade is not installed (apt-get install python3-yade)"

    def _start_worker(self, spec: PackSpec) -> PipeWorker:
        env = dict(os.environ, OMP_NUM_THREADS="1", HMPNM_YADE_PY_DIR=yade_py_dir() or "")
        env.setdefault("HOME", "/tmp")
        return PipeWorker(
            [yade_python(), "-u", str(WORKER)],
            env=env,
            start_timeout=float(self.options.get("start_timeout", 120.0)),
        )

    def _build_request(self, spec: PackSpec) -> tuple[dict[str, Any], dict | None]:
        from .templates import render_yade

        return {"scene": render_yade(spec, "worker"), "f0": spec.confining_force}, None

    @classmethod
    def standalone_files(
        cls,
        spec: PackSpec,
        *,
        case_id: str,
        forces: FloatArray,
        forces_note: str,
        steps: int,
    ) -> list[InputFile]:
        """scene.py (run it with Debian's python3) and the forces.csv it reads; YADE
        relaxes to the case's unbalanced-force tolerance, so ``steps`` is unused."""
        from .templates import comment_text, render_yade

        text = render_yade(
            spec, "standalone", case_id=case_id, script_name="scene.py",
            forces_file="forces.csv", forces_note=forces_note, positions_file="positions.csv",
            yade_py_dir=yade_py_dir() or "/usr/lib/x86_64-linux-gnu/yade-double/py",
        )  # fmt: skip
        note = comment_text(forces_note, "py", "forces_note")
        order = "J*(n+1)+I" if spec.is_lattice else "the pack's order"
        buf = io.StringIO()
        np.savetxt(
            buf, cls._check_forces(forces, spec), header=f"fx_N fy_N per grain ({order}): {note}"
        )
        return [
            InputFile(role="forces", name="forces.csv", text=buf.getvalue()),
            InputFile(role="script", name="scene.py", text=text),
        ]
