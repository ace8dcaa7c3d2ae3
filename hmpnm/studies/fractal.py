"""Mass dimension of invasion-percolation clusters from clusters of the same relative size.

Two estimators, both over a series of domain sizes L with the cluster taken at
breakthrough (centre injection, outlets on all four walls): the cluster's whole mass
M(L), and its mass within r = L/4 of the inlet, M(L/4; L).  Each grows like L^D; D is
the slope of the per-size mean of ln M against ln L.  Comparing clusters of the same
relative size removes the bias of fitting one breakthrough cluster's M(r) (which at
breakthrough is not yet grown out near its rim).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .. import network as nw
from ..errors import CaseError
from ..flow import invasion_percolation
from .checks import Row, verdict
from .on_pack import SQUARE, OnPack

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class ExponentFit:
    """D of M ∝ L^D from samples of ln M at several sizes L."""

    exponent: float
    stderr: float
    """The weighted fit's standard error (weights: each size's standard error of the
    mean of ln M over its samples), scaled up by √(χ²/dof) when that exceeds 1."""
    sizes: tuple[float, ...]
    samples: tuple[int, ...]
    """Independent samples per size."""
    mean_log_mass: tuple[float, ...]
    se_log_mass: tuple[float, ...]
    chi2_per_dof: float
    """Of the straight line through the per-size means (nan with two sizes)."""

    def local_exponents(self) -> list[float]:
        """Slopes between consecutive sizes (how far from a power law the data are)."""
        x, y = np.log(self.sizes), np.asarray(self.mean_log_mass)
        return list(np.diff(y) / np.diff(x))


def fit_exponent(sizes: Sequence[float], log_masses: Sequence[Sequence[float]]) -> ExponentFit:
    """Fit ln M = D ln L + c to the per-size means of ``log_masses`` (one sequence of
    independent ln M samples per size, at least two each; at least two sizes)."""
    if len(sizes) < 2 or len(sizes) != len(log_masses):
        raise CaseError("fit_exponent: needs one sample set per size and at least two sizes")
    x = np.log(np.asarray(sizes, dtype=float))
    samples = [np.asarray(s, dtype=float) for s in log_masses]
    if any(s.size < 2 for s in samples):
        raise CaseError("fit_exponent: needs at least two samples per size")
    y = np.array([s.mean() for s in samples])
    se = np.array([s.std(ddof=1) / math.sqrt(s.size) for s in samples])
    # A size whose samples all agree (a deterministic set) weighs like the best
    # measured one: its spread is zero, not its uncertainty.
    floor = max(float(se.max()) * 1e-6, 1e-12)
    w = 1.0 / np.maximum(se, floor) ** 2
    xm, ym = np.average(x, weights=w), np.average(y, weights=w)
    sxx = float(np.sum(w * (x - xm) ** 2))
    slope = float(np.sum(w * (x - xm) * (y - ym)) / sxx)
    resid = y - (ym + slope * (x - xm))
    dof = len(x) - 2
    chi2 = float(np.sum(w * resid**2) / dof) if dof > 0 else float("nan")
    stderr = math.sqrt(1.0 / sxx) * (math.sqrt(chi2) if dof > 0 and chi2 > 1 else 1.0)
    return ExponentFit(
        exponent=slope,
        stderr=stderr,
        sizes=tuple(float(s) for s in sizes),
        samples=tuple(s.size for s in samples),
        mean_log_mass=tuple(float(v) for v in y),
        se_log_mass=tuple(float(v) for v in se),
        chi2_per_dof=chi2,
    )


def mass_within(coords: FloatArray, centre: FloatArray, radius: float) -> int:
    """Cluster sites (rows of ``coords``, m) within ``radius`` (m) of ``centre``."""
    r = np.hypot(*(np.asarray(coords, dtype=float) - centre).T)
    return int(np.count_nonzero(r <= radius))


def throat_radius(net: nw.Network, seed: int, disorder: float = 0.3) -> FloatArray:
    """(Nt,) m: the throat radii :func:`hmpnm.network.from_pack` draws on ``net``'s pack
    with ``seed`` — r0 = ξ (a_i + a_j)/4 + max(g0, 0)/2, ξ = 1 + λ(2u − 1) — without
    rebuilding the rest of the network (its cost at 10⁶ pores is the IP's twice)."""
    rng = np.random.default_rng(seed)
    xi = 1.0 + disorder * (2.0 * rng.random(net.n_throats) - 1.0)
    x, rad, tg = net.particle_coords, net.particle_radius, net.throat_particles
    gap = np.hypot(*(x[tg[:, 1]] - x[tg[:, 0]]).T) - rad[tg[:, 0]] - rad[tg[:, 1]]
    return (rad[tg[:, 0]] + rad[tg[:, 1]]) / 4.0 * xi + np.maximum(gap, 0.0) / 2.0


@dataclass(frozen=True)
class BreakthroughMasses:
    """One IP cluster per throat-radius seed on one network, at breakthrough."""

    total: NDArray[np.int64]
    """M(L): pores invaded up to breakthrough (the inlet included)."""
    within: NDArray[np.int64]
    """M(L/4; L): those within a quarter of the box's side of the inlet."""


def breakthrough_masses(
    net: nw.Network, seeds: Sequence[int], trapping: bool, disorder: float = 0.3
) -> BreakthroughMasses:
    """IP from the centre of ``net`` (full domain) on the throat radii of each seed in
    ``seeds`` (:func:`throat_radius`: ``net`` as built with ``network.seed`` = seed),
    with or without trapping."""
    if net.domain != "full":
        raise CaseError(f"network.domain = {net.domain!r}: the estimators need 'full'")
    centre = net.pore_coords[net.inlet]
    total, within = [], []
    for seed in seeds:
        radius = throat_radius(net, int(seed), disorder)
        cluster = invasion_percolation(net, radius=radius, trapping=trapping)
        pores = cluster.pores_until_breakthrough()
        total.append(pores.size)
        within.append(mass_within(net.pore_coords[pores], centre, net.side / 4.0))
    return BreakthroughMasses(
        total=np.asarray(total, dtype=np.int64), within=np.asarray(within, dtype=np.int64)
    )


def dimension_rows(
    ns: tuple[int, ...],
    seeds: tuple[int, ...],
    on: OnPack = SQUARE,
    radii_seeds: int = 1,
    smoke: bool = False,
) -> tuple[list[Row], list[dict]]:
    """IP cluster at breakthrough (full domain, centre injection) at each size n, with
    and without trapping: D from M(L) and from M(L/4; L) (above).  On the
    lattice, ``seeds[i]`` throat-radius seeds at ``ns[i]``; on a random pack
    ``seeds[i]`` packs, each sample the mean ln M of ``radii_seeds`` radius draws on it."""
    logs: dict[tuple[str, bool], list[list[float]]] = {}
    sides = []
    for n, k in zip(ns, seeds, strict=True):
        nets = [on.ip_network(n, 0, "full")] if on.is_square else None
        per: dict[tuple[str, bool], list[float]] = {}
        side = []
        for p in range(1 if on.is_square else k):
            net = nets[0] if nets else on.ip_network(n, p, "full")
            side.append(net.side / net.spacing)
            draws = range(k) if on.is_square else range(p * radii_seeds, (p + 1) * radii_seeds)
            for trapping in (True, False):
                m = breakthrough_masses(net, draws, trapping)
                for est, values in (("M(L)", m.total), ("M(r ≤ L/4)", m.within)):
                    lm = np.log(values)
                    per.setdefault((est, trapping), []).extend(
                        lm.tolist() if on.is_square else [float(lm.mean())]
                    )
        sides.append(float(np.mean(side)))
        for key, v in per.items():
            logs.setdefault(key, []).append(v)
    rows, data = [], []
    unit = (
        f"{'/'.join(map(str, seeds))} throat-radius seeds per n"
        if on.is_square
        else f"{'/'.join(map(str, seeds))} packs per n, each sample the mean ln M of "
        f"{radii_seeds} throat-radius draws on one pack"
    )
    smoke_note = "smoke check at small sizes (its ± is wider than the full run's); " * smoke
    for (est, trapping), samples in logs.items():
        fit = fit_exponent(sides, samples)
        ref, src = (
            (1.82, "Wilkinson & Willemsen 1983 (IP with trapping)")
            if trapping
            else (91 / 48, "91/48, percolation cluster (IP without trapping)")
        )
        local = ", ".join(f"{d:.3f}" for d in fit.local_exponents())
        rows.append(
            Row(
                check=f"IP cluster mass dimension from {est} at breakthrough, "
                f"{'with' if trapping else 'without'} trapping{on.label}",
                measured=f"D = {fit.exponent:.3f} ± {fit.stderr:.3f} over L = "
                f"{sides[0]:.0f}–{sides[-1]:.0f} (n = {', '.join(map(str, ns))}); "
                f"local slopes {local}",
                reference=f"{ref:.3f}",
                source=src,
                tolerance="± 0.03",
                status=verdict(abs(fit.exponent - ref) <= 0.03),
                note=smoke_note
                + f"slope of the per-size mean ln M against ln L, ± its weighted fit's "
                f"standard error (weights: the seeds' standard error of each mean; "
                f"χ²/dof = {fit.chi2_per_dof:.2f}); {unit}; full domain, centre injection",
            )
        )
        data.append(
            {
                "estimator": est,
                "trapping": trapping,
                "L": list(fit.sizes),
                "mean": list(fit.mean_log_mass),
                "se": list(fit.se_log_mass),
                "D": fit.exponent,
                "stderr": fit.stderr,
                "reference": ref,
                "local": fit.local_exponents(),
            }
        )
    return rows, data
