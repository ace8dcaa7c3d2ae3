"""Pure physics over numpy arrays, SI units throughout: pore scale, contacts,
the pressure→force and position→radius maps, outcome thresholds and (in
:mod:`hmpnm.physics.dimensionless`) the paper's dimensionless numbers."""

from __future__ import annotations

from .contact import (
    confining_contact_force,
    hertz_force,
    hertz_overlap,
    hertz_stiffness,
    initial_contraction,
)
from .forces import CORNER_SIGNS, FORCE_AREA_FACTOR, force_matrix, pore_forces, throat_radii
from .outcomes import DEFORMATION_FRACTION, deformation_threshold, displacement_rmsd
from .pore import conductance, entry_pressure, pore_volume

__all__ = [
    "CORNER_SIGNS",
    "DEFORMATION_FRACTION",
    "FORCE_AREA_FACTOR",
    "conductance",
    "confining_contact_force",
    "deformation_threshold",
    "displacement_rmsd",
    "entry_pressure",
    "force_matrix",
    "hertz_force",
    "hertz_overlap",
    "hertz_stiffness",
    "initial_contraction",
    "pore_forces",
    "pore_volume",
    "throat_radii",
]
