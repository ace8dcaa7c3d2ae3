"""Rows of ``hmpnm validate`` with closed-form references: one Poiseuille throat,
a uniform lattice of them, Hertz contacts in series (each a :class:`~.checks.Row`)."""

from __future__ import annotations

import math

import numpy as np
from scipy import integrate

from .. import network as nw
from ..backends import get as get_backend
from ..backends.base import pack_spec
from ..case import paper
from ..flow import permeability
from ..physics import hertz_overlap
from ..physics.pore import conductance
from .checks import Row, verdict


def poiseuille_single_throat() -> Row:
    """One throat's conductance (the engine's ``conductance``) against Q/ΔP from the
    parabolic Hagen–Poiseuille velocity u(ρ) = ΔP (r² − ρ²) / (4 μ L), integrated
    over the cross-section numerically (r = 0.5 mm, L = 2 mm, water)."""
    r, length, mu, dp = 0.5e-3, 2e-3, 1e-3, 100.0
    q, _ = integrate.quad(
        lambda rho: 2 * math.pi * rho * dp * (r**2 - rho**2) / (4 * mu * length),
        0.0, r, epsabs=0.0, epsrel=1e-13,
    )  # fmt: skip
    g = float(conductance(r, length, mu))
    err = abs(g * dp / q - 1)
    return Row(
        check="one Poiseuille throat: conductance × ΔP against the integrated velocity profile",
        measured=f"Q = {g * dp:.9e} m³/s (rel. error {err:.1e})",
        reference=f"∫ 2πρ u(ρ) dρ = {q:.9e} m³/s",
        source="Hagen–Poiseuille: laminar flow in a circular tube",
        tolerance="1e-10 relative",
        status=verdict(err <= 1e-10),
    )


def poiseuille_permeability() -> Row:
    """A uniform lattice (λ = 0) of Poiseuille throats has k = π r⁴ / (16 a d)."""
    net = nw.lattice(n=20, disorder=0.0)
    a, d = net.grain_radius, net.spacing
    r = float(net.throat_radius[0])
    expected = math.pi * r**4 / (16 * a * d)
    k = permeability(net)
    err = abs(k / expected - 1)
    return Row(
        check="uniform-lattice permeability (Hagen–Poiseuille throats)",
        measured=f"{k:.6e} m² (rel. error {err:.1e})",
        reference=f"π r⁴/(16 a d) = {expected:.6e} m²",
        source="Hagen–Poiseuille law in series and parallel",
        tolerance="1e-9 relative",
        status=verdict(err <= 1e-9),
    )


def hertz_two_contacts() -> Row:
    """One free grain between two held ones, pushed by f: F_l − F_r = f and
    h(F_l) + h(F_r) = 2 h0, solved here by bisection, against the spring backend."""
    case = paper("S17").replace(**{"network.n": 2})
    net = nw.from_case(case)
    spec = pack_spec(net, case)
    free = np.flatnonzero(~spec.fixed[:, 0])
    f = 0.3 * spec.confining_force
    forces = np.zeros_like(spec.positions)
    forces[free, 0] = f
    with get_backend("spring")() as be:
        be.build(spec)
        be.apply_forces(forces)
        be.solve()
        u = be.positions()[free, 0] - spec.positions[free, 0]
    h0, e, a = spec.initial_overlap, spec.effective_modulus, spec.radius
    lo, hi = 0.0, f + 2 * spec.confining_force  # F_r in [0, ...]: the left contact pushes
    for _ in range(200):
        fr = 0.5 * (lo + hi)
        gap = float(hertz_overlap(fr + f, e, a) + hertz_overlap(fr, e, a)) - 2 * h0
        lo, hi = (lo, fr) if gap > 0 else (fr, hi)
    expected = float(hertz_overlap(fr + f, e, a)) - h0  # the grain moves by the left's extra
    err = float(np.max(np.abs(u / expected - 1)))
    return Row(
        check="Hertz contacts in series (one free grain, spring backend)",
        measured=f"u = {u[0] * 1e6:.6f} µm (rel. error {err:.1e})",
        reference=f"{expected * 1e6:.6f} µm",
        source="Hertz (1882) F = (4/3) E* √(a/2) h^{3/2}, equilibrium solved by bisection",
        tolerance="1e-8 relative",
        status=verdict(err <= 1e-8),
    )
