"""Backend "yade": the grain pack in YADE (Debian's python3-yade), run as a worker.

YADE's Python module loads only in Debian's own /usr/bin/python3, so the pack
lives in a long-lived worker process of that interpreter, spoken to over its
stdin/stdout pipes (:mod:`hmpnm.backends._pipe`): never a network socket,
never the ``yade`` launcher (which listens on TCP 9000 and 21000).  The
worker builds the scene from dem_templates/yade_scene.py.j2 once; every
coupling step sends the fluid forces, relaxes to quasi-static equilibrium and
returns the grain positions.  Every exchange has a timeout; a crashed or hung
worker becomes a :class:`~hmpnm.errors.BackendError` with its stderr tail.

Interpreter: ``HMPNM_YADE_PYTHON`` or /usr/bin/python3; module folder:
``HMPNM_YADE_PY_DIR`` or the first /usr/lib/*/yade*/py holding yade.
"""

from __future__ import annotations

import glob
import os
import time
from pathlib import Path
from typing import ClassVar

import numpy as np

from ..errors import BackendError, BackendUnavailable, MechanicsDidNotConverge
from ._pipe import PipeWorker, WorkerRequestError
from .base import Backend, FloatArray, PackSpec, SolveInfo

WORKER = Path(__file__).with_name("yade_worker.py")

#: A relaxation counts as a rearrangement when a grain moves more than this many
#: radii at once (a collapse), or when contacts beyond the lattice's appear.
JUMP_RADII = 0.5


def yade_python() -> str:
    return os.environ.get("HMPNM_YADE_PYTHON", "/usr/bin/python3")


def yade_py_dir() -> str | None:
    """The folder holding Debian's yade module (its dist-packages link is dangling)."""
    env = os.environ.get("HMPNM_YADE_PY_DIR")
    if env:
        return env
    hits = sorted(glob.glob("/usr/lib/*/yade*/py/yade/__init__.py"))
    return str(Path(hits[0]).parent.parent) if hits else None


class YadeBackend(Backend):
    """DEM grain pack in YADE: Hertz–Mindlin contacts, friction, full geometry.

    Options: ``start_timeout`` (s, default 120).  Numerics come from the
    case's [dem] settings (time-step safety, tolerances, damping, steps,
    timeout per exchange).
    """

    name = "yade"
    default_coupling_every: ClassVar[int] = 25

    @classmethod
    def available(cls) -> bool:
        return yade_py_dir() is not None and os.path.exists(yade_python())

    @classmethod
    def unavailable_reason(cls) -> str:
        if not os.path.exists(yade_python()):
            return f"no interpreter at {yade_python()} (set HMPNM_YADE_PYTHON)"
        return "Debian's python3-yade is not installed (apt-get install python3-yade)"

    def build(self, spec: PackSpec) -> None:
        from ..templates import render_yade

        if not self.available():
            raise BackendUnavailable(f"yade: {self.unavailable_reason()}")
        self.spec = spec
        self.timeout = float(spec.dem.timeout_s)
        env = dict(os.environ, OMP_NUM_THREADS="1", HMPNM_YADE_PY_DIR=yade_py_dir() or "")
        env.setdefault("HOME", "/tmp")
        try:
            self.worker = PipeWorker(
                [yade_python(), "-u", str(WORKER)],
                env=env,
                start_timeout=float(self.options.get("start_timeout", 120.0)),
            )
            text = render_yade(spec, "worker")
            arrays = None
            if spec.dem.jitter > 0:
                rng = np.random.default_rng(spec.seed)
                arrays = {
                    "jitter": rng.uniform(-1, 1, spec.positions.shape)
                    * spec.dem.jitter
                    * spec.radius
                }
            info = self.worker.request(
                "build",
                arrays=arrays,
                timeout=self.timeout,
                scene=text,
                f0=spec.confining_force,
            )
        except WorkerRequestError as exc:
            self.close()
            raise BackendError(f"yade: building the scene failed: {exc}") from None
        self.build_info = info
        x0 = info["pos0"]
        if x0.shape != spec.positions.shape or not np.allclose(
            x0, spec.positions, rtol=0, atol=1e-9 * spec.radius
        ):  # pos0 is read before any jitter
            self.close()
            raise BackendError("yade: the scene's grains are not the pack's lattice")
        self._x = x0.copy()
        self._forces = np.zeros_like(x0)
        self.rearranged = False
        self._first = True

    def apply_forces(self, forces: FloatArray) -> None:
        spec = self._require_spec()
        f = self._check_forces(forces, spec)
        self._forces = f
        self.worker.request("set_forces", arrays={"F": f}, timeout=self.timeout)

    def solve(self) -> SolveInfo:
        spec = self._require_spec()
        dem = spec.dem
        t0 = time.perf_counter()
        r = self.worker.request(
            "relax",
            timeout=self.timeout,
            tol=dem.unbalanced_tol,
            load_tol=10 * dem.unbalanced_tol,
            max_steps=dem.max_steps,
            check_every=200,
            min_steps=dem.settle_steps if self._first else 0,
        )
        self._first = False
        if r["blown_up"]:
            raise MechanicsDidNotConverge(
                f"yade: the relaxation blew up (kinetic energy {r['kinetic_energy_J']:.3g} J, "
                f"unbalanced ratio {r['ratio']:.3g}) with time step "
                f"{self.build_info['dt']:.3g} s = {dem.timestep_safety:g} x the P-wave critical "
                f"step {self.build_info['dt_pwave']:.3g} s; lower [dem] timestep_safety below 1"
            )
        if not r["converged"]:
            raise MechanicsDidNotConverge(
                f"yade: unbalanced-force ratio {r['ratio']:.3g} still above "
                f"{dem.unbalanced_tol:g} after {r['steps']} steps ([dem] max_steps)"
            )
        self._x = r["pos"]
        jump = r["max_jump_m"] > JUMP_RADII * spec.radius
        rearranged = r["gained"] > 0 or jump
        details = {
            "steps": r["steps"],
            "contacts_lost": r["lost"],
            "contacts_gained": r["gained"],
            "max_jump_m": r["max_jump_m"],
            "max_overlap_m": r["max_overlap_m"],
            "dem_wall_s": r["wall_s"],
        }
        if rearranged:
            details["rearranged"] = {
                "contacts_lost": int(r["lost"]),
                "contacts_gained": int(r["gained"]),
                "first_gained_pairs": r["gained_pairs"][:10].tolist(),
                "max_jump_m": float(r["max_jump_m"]),
            }
        self.rearranged |= rearranged
        return SolveInfo(
            converged=True,
            iterations=int(r["steps"]),
            residual=float(r["ratio"]),
            open_contacts=int(r["lost"]),
            fractured=r["lost"] > 0,
            rearranged=rearranged,
            wall_s=time.perf_counter() - t0,
            details=details,
        )

    def positions(self) -> FloatArray:
        self._require_spec()
        return self._x.copy()

    @property
    def worker_pid(self) -> int | None:
        w = getattr(self, "worker", None)
        return None if w is None else w.pid

    def close(self) -> None:
        w = getattr(self, "worker", None)
        if w is not None:
            w.close()
            self.worker = None
