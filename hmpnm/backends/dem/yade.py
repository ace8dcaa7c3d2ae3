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

from ...errors import BackendError
from ..base import FloatArray, InputFile, PackSpec
from ._pipe import PipeWorker
from .client import DemBackend

WORKER = Path(__file__).with_name("yade_worker.py")
#: ``Ig2_Sphere_Sphere_ScGeom.avoidGranularRatcheting``'s default in YADE (2023.02a).
YADE_DEFAULT_AGR = True


def _ratcheting_option(options: dict[str, Any]) -> bool | None:
    """``options["avoid_granular_ratcheting"]`` as a bool, None where absent or None;
    anything but a bool is refused (a string "false" would be truthy in the scene)."""
    value = options.get("avoid_granular_ratcheting")
    if value is None or isinstance(value, bool):
        return value
    if isinstance(value, np.bool_):
        return bool(value)
    raise BackendError(
        f"yade: avoid_granular_ratcheting must be true or false, not {type(value).__name__} "
        f"{value!r}"
    )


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

    Options: ``start_timeout`` (s, default 120); ``avoid_granular_ratcheting``
    (bool, default YADE's own, True): ``Ig2_Sphere_Sphere_ScGeom``'s flag of the
    same name.  True: the shear increment is α(Δu_j − Δu_i)·t − a(Δθ_i + Δθ_j),
    α = 2a/(2a − δ) (McNamara's constant branch vector); False: the relative
    displacement of the material points at the contact point,
    (Δu_j − Δu_i)·t − (a − δ/2)(Δθ_i + Δθ_j), as LIGGGHTS' default surface
    model (docs/backends.md).  Numerics come from the case's [dem] settings
    (time-step safety, tolerances, damping, steps, timeout per exchange).
    """

    name = "yade"
    option_names = frozenset({"start_timeout", "avoid_granular_ratcheting"})

    def __init__(self, **options: Any) -> None:
        super().__init__(**options)
        self._ratcheting_flag()  # refuse a non-bool before any worker starts

    def _ratcheting_flag(self) -> bool | None:
        """The option as given (None: not set, YADE's default)."""
        return _ratcheting_option(self.options)

    def solver_settings(self) -> dict[str, Any]:
        """Which shear-increment law ran (summary.json's ``solver``): the flag the
        engine reported at build, else the one asked for (else YADE's default)."""
        held = getattr(self, "build_info", {}).get("avoid_granular_ratcheting")
        if held:
            return {"yade_avoid_granular_ratcheting": bool(held[0])}
        flag = self._ratcheting_flag()
        return {"yade_avoid_granular_ratcheting": YADE_DEFAULT_AGR if flag is None else flag}

    def build(self, spec: PackSpec) -> None:
        super().build(spec)
        held = self.build_info.get("avoid_granular_ratcheting")
        want = self._ratcheting_flag()
        if want is not None and held is not None and list(held) != [want]:
            self.close()
            raise BackendError(
                f"yade: the scene holds avoidGranularRatcheting={held}, not [{want}] as asked"
            )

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

        scene = render_yade(spec, "worker", avoid_granular_ratcheting=self._ratcheting_flag())
        return {"scene": scene, "f0": spec.confining_force}, None

    @classmethod
    def standalone_files(
        cls,
        spec: PackSpec,
        *,
        case_id: str,
        forces: FloatArray,
        forces_note: str,
        steps: int,
        avoid_granular_ratcheting: bool | None = None,
    ) -> list[InputFile]:
        """scene.py (run it with Debian's python3) and the forces.csv it reads; YADE
        relaxes to the case's unbalanced-force tolerance, so ``steps`` is unused.
        ``avoid_granular_ratcheting``: as the backend option (None: YADE's default)."""
        from .templates import comment_text, render_yade

        flag = _ratcheting_option({"avoid_granular_ratcheting": avoid_granular_ratcheting})
        text = render_yade(
            spec, "standalone", case_id=case_id, script_name="scene.py",
            forces_file="forces.csv", forces_note=forces_note, positions_file="positions.csv",
            yade_py_dir=yade_py_dir() or "/usr/lib/x86_64-linux-gnu/yade-double/py",
            avoid_granular_ratcheting=flag,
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
