"""Backend "rigid": grains never move (flow only)."""

from __future__ import annotations

import numpy as np

from .base import Backend, FloatArray, PackSpec, SolveInfo


class RigidBackend(Backend):
    """The least model: fluid forces act on nothing, throats keep their radii."""

    name = "rigid"
    option_names: frozenset[str] = frozenset()
    deformable = False

    def build(self, spec: PackSpec) -> None:
        self.spec = spec
        self._x = spec.positions.copy()

    def apply_forces(self, forces: FloatArray) -> None:
        self._check_forces(forces, self._require_spec())

    def solve(self) -> SolveInfo:
        self._require_spec()
        return SolveInfo(
            converged=True, iterations=0, residual=0.0, open_contacts=0, fractured=False
        )

    def positions(self) -> FloatArray:
        self._require_spec()
        return np.array(self._x)
