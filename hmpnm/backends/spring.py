"""Backend "spring": the paper's normal-only Hertzian block-spring pack of MODEL.md §5
(no shear, no rotation; 35–130 % off the converged DEM references in max |u| at
n = 20, 66–178 % at n = 50, data/model_errors.csv), solved to its force tolerance.

With small-rotation (axial) kinematics a horizontal pair's overlap depends on
x only and a vertical pair's on y only, so the pack is a set of independent
1-D Hertz chains: rows carry x, columns carry y.  Each chain runs between two
held grains (the supports of MODEL.md §4).  Along a chain with external
forces f_k on its free grains, equilibrium gives every contact force from the
first one, F_k = F_0 + Σ_{i≤k} f_i, and the held ends fix its length:

    Φ(F_0) = Σ_k (2a − h(F_0 + S_k)) = L,      h(F) = (3F / (4E*√(a/2)))^{2/3}

Φ is convex and decreasing, so a safeguarded Newton iteration finds F_0 for
all chains at once.  Contacts carry no tension: if even with the weakest
contact just touching (F_0 = −min S_k) the chain is shorter than L, that
contact opens — the pack fractures there — and carries the gap; equal minima
share it equally (the documented rule for a grain between two open contacts).
The solve stops when the unbalanced force left, |Φ − L| / |Φ'|, is below the
tolerance, and raises :class:`~hmpnm.errors.MechanicsDidNotConverge` otherwise.
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..errors import BackendError, MechanicsDidNotConverge
from .base import Backend, FloatArray, PackSpec, SolveInfo


@dataclass(frozen=True)
class Chains:
    """Chains of one length: grains (S, m) along ``axis`` (S,), both ends held."""

    grains: np.ndarray
    axis: np.ndarray
    length: np.ndarray
    """(S,) distance between the two held end grains along the axis, m."""


def chains_of(spec: PackSpec) -> list[Chains]:
    """Split every grain row (x) and column (y) into chains between held grains."""
    m = spec.n + 1
    gidx = np.arange(m * m).reshape(m, m)  # [J, I]
    groups: dict[int, list[tuple[np.ndarray, int]]] = {}
    for axis in (0, 1):
        lines = gidx if axis == 0 else gidx.T
        for line in lines:
            held = spec.fixed[line, axis]
            if not held[0] or not held[-1]:
                raise BackendError(
                    "spring: every grain row and column must end in held grains "
                    f"(axis {axis}, grains {line[0]}..{line[-1]})"
                )
            stops = np.flatnonzero(held)
            for a, b in itertools.pairwise(stops):
                if b - a >= 2:  # at least one free grain between
                    groups.setdefault(b - a + 1, []).append((line[a : b + 1], axis))
    out = []
    for items in groups.values():
        grains = np.array([g for g, _ in items], dtype=np.int64)
        axis_arr = np.array([ax for _, ax in items], dtype=np.int64)
        x = spec.positions[grains, axis_arr[:, None]]
        out.append(Chains(grains=grains, axis=axis_arr, length=x[:, -1] - x[:, 0]))
    return out


@njit(cache=True)
def _solve_chains_bracketed(
    s_in, length, radius, modulus, tol, fscale, max_iter, f0_guess, h_out, f_out
):  # pragma: no cover
    """Compiled twin of :func:`solve_chains_reference`, warm-started from f0_guess.

    s_in: (S, m−1) partial sums S_k of the free-grain forces (S_0 = 0).
    Writes overlaps and contact forces; returns (iterations, residual, status)
    with status 0 converged, 1 not converged.
    """
    n_chain, nc = s_in.shape
    c = 4.0 * modulus * np.sqrt(radius / 2.0) / 3.0
    two_a = 2.0 * radius
    it_max = 0
    res_max = 0.0
    status = 0
    for ch in range(n_chain):
        smin = s_in[ch, 0]
        for k in range(nc):
            smin = min(smin, s_in[ch, k])
        f_min = -smin
        # Length with the weakest contact just touching.
        phi_min = 0.0
        for k in range(nc):
            fk = f_min + s_in[ch, k]
            r = np.cbrt(fk / c) if fk > 0.0 else 0.0
            phi_min += two_a - r * r
        if phi_min < length[ch]:
            gap = length[ch] - phi_min
            n_tied = 0
            tol_s = 1e-12 * (1.0 + abs(smin))
            for k in range(nc):
                if s_in[ch, k] - smin <= tol_s:
                    n_tied += 1
            for k in range(nc):
                fk = f_min + s_in[ch, k]
                f_out[ch, k] = max(fk, 0.0)
                if s_in[ch, k] - smin <= tol_s:
                    h_out[ch, k] = -gap / n_tied
                    f_out[ch, k] = 0.0
                else:
                    r = np.cbrt(fk / c)
                    h_out[ch, k] = r * r
            f0_guess[ch] = f_min
            continue
        # Newton on the convex, decreasing g = Φ − L: from the left of the root it
        # never overshoots; from the right one step lands left (or is bisected).
        lo = f_min
        hi = np.inf
        f0 = f0_guess[ch] if f0_guess[ch] > f_min else f_min + fscale
        res = np.inf
        it = 0
        while it < max_iter:
            it += 1
            ph = 0.0
            dph = 0.0
            touching = False
            for k in range(nc):
                fk = f0 + s_in[ch, k]
                if fk > 0.0:
                    r = np.cbrt(fk / c)
                    h = r * r
                    ph += two_a - h
                    dph -= (2.0 / 3.0) * h / fk
                else:
                    ph += two_a
                    touching = True
            g = ph - length[ch]
            # At a touching contact the slope is infinite: no convergence test there.
            res = np.inf if touching or dph == 0.0 else abs(g / dph)
            floor = 64.0 * 2.2e-16 * (two_a * nc / abs(dph) + abs(f0)) if dph != 0.0 else 0.0
            if res < tol or (tol > 0.0 and res < floor):
                break
            if g > 0.0:
                lo = f0
            else:
                hi = f0
            step = f0 - g / dph if not touching else np.nan
            if np.isfinite(step) and lo < step < hi:
                f0 = step
            elif np.isfinite(hi):
                f0 = 0.5 * (lo + hi)
            else:
                f0 = lo + 2.0 * (lo - f_min) + fscale
        if not (res < tol or (tol > 0.0 and res < floor)):
            status = 1
        it_max = max(it_max, it)
        res_max = max(res_max, res)
        f0_guess[ch] = f0
        for k in range(nc):
            fk = f0 + s_in[ch, k]
            f_out[ch, k] = fk
            r = np.cbrt(fk / c) if fk > 0.0 else 0.0
            h_out[ch, k] = r * r
    return it_max, res_max, status


@njit(cache=True)
def _solve_chains(
    s_in, length, radius, modulus, tol, fscale, max_iter, f0_state, h_state, h_out, f_out
):  # pragma: no cover
    """Joint Newton on (F_0, h_k) for every chain, warm-started from the previous
    solution (one square root and one division per contact and iteration); chains
    that open a contact, or do not settle, go to the bracketed solve, which is
    exact there.

    Same arguments and returns as :func:`_solve_chains_bracketed` plus the
    overlap state ``h_state`` (S, m−1)."""
    n_chain, nc = s_in.shape
    c = 4.0 * modulus * np.sqrt(radius / 2.0) / 3.0
    two_a = 2.0 * radius
    it_max = 0
    res_max = 0.0
    status = 0
    redo = np.zeros(n_chain, dtype=np.bool_)
    ik = np.empty(nc)
    rk = np.empty(nc)
    for ch in range(n_chain):
        f0 = f0_state[ch]
        ok = False
        res = np.inf
        it = 0
        if h_state[ch, 0] < 0.0:
            # The chain was open at the last solve: the bracketed solve decides at once.
            redo[ch] = True
            continue
        for it in range(1, max_iter + 1):  # noqa: B007 - `it` is read after the loop
            length_res = -length[ch]
            inv = 0.0
            r_over = 0.0
            fres = 0.0
            bad = False
            for k in range(nc):
                h = h_state[ch, k]
                if h <= 0.0:
                    bad = True
                    break
                sq = np.sqrt(h)
                r = f0 + s_in[ch, k] - c * h * sq
                inv_k = 1.0 / (1.5 * c * sq)
                ik[k] = inv_k
                rk[k] = r
                length_res += two_a - h
                inv += inv_k
                r_over += r * inv_k
                fres = max(fres, abs(r))
            if bad:
                break
            res = max(fres, abs(length_res) / inv)
            # Below the round-off of the chain length no iteration can help.
            floor = 64.0 * 2.2e-16 * two_a * nc / inv + 64.0 * 2.2e-16 * abs(f0)
            if res < tol or (tol > 0.0 and res < floor):
                ok = True
                break
            df0 = (length_res - r_over) / inv
            f0 += df0
            for k in range(nc):
                h_state[ch, k] += (rk[k] + df0) * ik[k]
        if not ok:
            redo[ch] = True
            continue
        f0_state[ch] = f0
        it_max = max(it_max, it)
        res_max = max(res_max, res)
        for k in range(nc):
            h_out[ch, k] = h_state[ch, k]
            f_out[ch, k] = f0 + s_in[ch, k]
    n_redo = 0
    for ch in range(n_chain):
        if redo[ch]:
            n_redo += 1
    if n_redo > 0:
        # Plain loops, not np.flatnonzero and fancy indexing: each numpy function a
        # kernel uses is one more compile at first use.
        idx = np.empty(n_redo, dtype=np.int64)
        sub_s = np.empty((n_redo, nc))
        sub_len = np.empty(n_redo)
        sub_f0 = np.empty(n_redo)
        a = 0
        for ch in range(n_chain):
            if redo[ch]:
                idx[a] = ch
                sub_len[a] = length[ch]
                sub_f0[a] = f0_state[ch]
                for k in range(nc):
                    sub_s[a, k] = s_in[ch, k]
                a += 1
        sub_h = np.empty((n_redo, nc))
        sub_f = np.empty((n_redo, nc))
        it2, res2, st2 = _solve_chains_bracketed(
            sub_s, sub_len, radius, modulus, tol, fscale, max_iter, sub_f0, sub_h, sub_f
        )
        for a in range(idx.size):
            ch = idx[a]
            f0_state[ch] = sub_f0[a]
            for k in range(nc):
                h_out[ch, k] = sub_h[a, k]
                f_out[ch, k] = sub_f[a, k]
                h_state[ch, k] = sub_h[a, k] if sub_h[a, k] > 0.0 else two_a * 1e-6
            # Remember an open chain (flag in its first entry) for the next solve.
            for k in range(nc):
                if sub_h[a, k] < 0.0:
                    h_state[ch, 0] = -1.0
                    break
        it_max = max(it_max, it2)
        res_max = max(res_max, res2)
        status = max(status, st2)
    return it_max, res_max, status


@njit(cache=True)
def _relax(
    forces, grains, axis, length, x, radius, modulus, tol, fscale, max_iter, f0_state, h_state
):  # pragma: no cover
    """One spring solve of a group of chains: forces (Nq, 2) in, positions x
    (Nq, 2) updated in place.  Returns (iterations, residual, status, open contacts,
    largest overlap)."""
    n_chain, m = grains.shape
    nc = m - 1
    s = np.zeros((n_chain, nc))
    for ch in range(n_chain):
        acc = 0.0
        ax = axis[ch]
        for k in range(1, nc):
            acc += forces[grains[ch, k], ax]
            s[ch, k] = acc
    h = np.empty((n_chain, nc))
    fk = np.empty((n_chain, nc))
    it, res, status = _solve_chains(
        s, length, radius, modulus, tol, fscale, max_iter, f0_state, h_state, h, fk
    )
    n_open = 0
    h_max = 0.0
    two_a = 2.0 * radius
    for ch in range(n_chain):
        ax = axis[ch]
        pos = x[grains[ch, 0], ax]
        for k in range(nc - 1):
            if h[ch, k] < 0.0:
                n_open += 1
            h_max = max(h_max, h[ch, k])
            pos += two_a - h[ch, k]
            x[grains[ch, k + 1], ax] = pos
        if h[ch, nc - 1] < 0.0:
            n_open += 1
        h_max = max(h_max, h[ch, nc - 1])
    return it, res, status, n_open, h_max


class SpringBackend(Backend):
    """Hertzian block-spring mechanics on independent chains (no shear, no buckling).

    Options: ``tol`` (force tolerance relative to F0, the solve stops when the
    unbalanced force is below tol·F0; default 1e-10; 0 cannot be met),
    ``max_iter`` (Newton iterations per chain, default 100).
    """

    name = "spring"
    follows_grains = False  # its chains are the lattice's, whatever the network
    option_names = frozenset({"tol", "max_iter"})

    @classmethod
    def refuses_pack(cls, kind: str) -> str | None:
        if kind == "square":
            return None
        return (
            f"spring: the block-spring chains are the square lattice's rows and columns; "
            f"a {kind} pack needs backend 'contact' (or yade, liggghts)"
        )

    def build(self, spec: PackSpec) -> None:
        if not spec.is_lattice:
            raise BackendError(self.refuses_pack(spec.kind))
        self.spec = spec
        tol = float(self.options.get("tol", 1e-10))
        if not tol >= 0:
            raise BackendError(f"spring: tol = {tol!r}: allowed range is [0, inf)")
        self.tol = tol * spec.confining_force
        self.max_iter = int(self.options.get("max_iter", 100))
        self.groups = chains_of(spec)
        self._x = spec.positions.copy()
        self._forces = np.zeros_like(self._x)
        self._f0 = [np.full(len(g.axis), spec.confining_force) for g in self.groups]
        self._h = [
            np.full((len(g.axis), g.grains.shape[1] - 1), spec.initial_overlap) for g in self.groups
        ]

    def apply_forces(self, forces: FloatArray) -> None:
        self._forces = self._check_forces(forces, self._require_spec())

    def solve(self) -> SolveInfo:
        spec = self._require_spec()
        t0 = time.perf_counter()
        iters, resid, n_open, h_max = 0, 0.0, 0, 0.0
        for g, f0, h_state in zip(self.groups, self._f0, self._h, strict=True):
            it, res, status, opened, hm = _relax(
                self._forces, g.grains, g.axis, g.length, self._x, spec.radius,
                spec.effective_modulus, self.tol, spec.confining_force, self.max_iter, f0,
                h_state,
            )  # fmt: skip
            if status != 0:
                raise MechanicsDidNotConverge(
                    f"spring: a Hertz chain's unbalanced force {res:.3g} N is above the "
                    f"tolerance {self.tol:.3g} N after {it} Newton iterations"
                )
            iters = max(iters, int(it))
            resid = max(resid, float(res))
            n_open += int(opened)
            h_max = max(h_max, float(hm))
        if not np.all(np.isfinite(self._x)):
            raise MechanicsDidNotConverge("spring: non-finite grain positions")
        return SolveInfo(
            converged=True,
            iterations=iters,
            residual=resid,
            open_contacts=n_open,
            fractured=n_open > 0,
            wall_s=time.perf_counter() - t0,
            details={"max_overlap_m": h_max},
        )

    def positions(self) -> FloatArray:
        self._require_spec()
        return self._x.copy()


def ahead_of_time() -> list[tuple[object, tuple]]:
    """The compiled kernel :meth:`SpringBackend.solve` calls, with its signature, for
    compiling it before the first solve (:mod:`hmpnm.jobs.precompile`)."""
    from numba import types

    f1, f2 = types.float64[::1], types.float64[:, ::1]
    i1, i2 = types.int64[::1], types.int64[:, ::1]
    f, i = types.float64, types.int64
    forces = types.float64[::1, :]  # the coupling's force matrix is Fortran-ordered
    return [(_relax, (forces, i2, i1, f1, f2, f, f, f, f, i, f1, f2))]
