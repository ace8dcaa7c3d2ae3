"""The slow, obvious dynamic drainage engine: the oracle of :class:`~hmpnm.flow.DynamicDrainage`."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..errors import CaseError, FlowDidNotConverge
from ..flow.stepper import DrainageState, FlowEvent, Stepper
from ..network import Network
from ..physics.pore import conductance, entry_pressure
from .solvers import DirectSolver, LowRankSolver

FloatArray = NDArray[np.float64]


class ReferenceDrainage(Stepper):
    """The slow, obvious implementation of :class:`DynamicDrainage` (the test oracle).

    Piston-like drainage at constant injection rate with capillary thresholds,
    viscous pressure drops in both fluids, and trapping (MODEL.md §3).

    A stepper: :meth:`step` advances to the next pore-filling event and returns
    it.  Pressures are constant between events, so each interval is solved
    exactly: an active-set solve decides which menisci move (those with
    p_i − p_j > Pc carry q = g (p_i − p_j − Pc)), then time advances until the
    first filling pore is full.  :meth:`update_radii` changes throat radii
    (entry pressures and conductances) between steps, as mechanics does.

    The inlet pore is full of invading fluid at t = 0; injected volume Q·t
    equals the invaded volume minus the inlet pore's volume.  Trapped pores
    keep the pressure they had when they were cut off.
    """

    def __init__(
        self,
        network: Network,
        *,
        interfacial_tension: float,
        invading_viscosity: float,
        defending_viscosity: float,
        rate: float,
        contact_angle: float = 0.0,
        radius: FloatArray | None = None,
        solver: str = "direct",
        max_rank: int = 48,
        max_iterations: int = 200,
    ) -> None:
        if rate <= 0:
            raise CaseError(f"rate = {rate!r}: allowed range is (0, 1] m3_per_s")
        self.network = network
        self.gamma = float(interfacial_tension)
        self.theta = float(contact_angle)
        self.mu_in = float(invading_viscosity)
        self.mu_def = float(defending_viscosity)
        self.rate = float(rate)
        self.max_iterations = int(max_iterations)
        n_p = network.n_pores
        self.conns = network.throat_conns
        self._indptr, self._nbrs, self._thr = network.adjacency
        self.volume = network.pore_volume.astype(float)
        self.total_volume = float(self.volume.sum())

        self.invaded = np.zeros(n_p, dtype=bool)
        self.trapped = np.zeros(n_p, dtype=bool)
        self.invader_volume = np.zeros(n_p)
        self.pressure = np.zeros(n_p)
        self.time = 0.0
        self.events = 0
        self.done = False
        self.breakthrough = False
        self.total_iterations = 0
        self._mark = np.zeros(n_p, dtype=np.int64)
        self._stamp = 0
        self._ground_value = np.zeros(n_p)
        self._frozen = np.zeros(n_p)
        self._static_version = 0
        self._static_cache: tuple[int, dict] | None = None
        self._open_base: set[int] = set()
        self._base_sign: dict[int, float] = {}

        cls = {"lowrank": LowRankSolver, "direct": DirectSolver}.get(solver)
        if cls is None:
            raise CaseError(f"solver = {solver!r}: must be 'lowrank' or 'direct'")
        self._set_radii(network.throat_radius if radius is None else radius)
        # The invading cluster is sealed whenever no meniscus is open, which makes
        # the true matrix singular; the solver's base matrices carry a ground at
        # the inlet (taken off again by a rank-one term) so they never are.
        self.solver = cls(
            self.conns,
            n_p,
            network.outlets,
            max_rank=max_rank,
            stabilizer={network.inlet: self._ground_scale},
        )
        self.open: set[int] = set()
        self.candidates: set[int] = set()
        inlet = network.inlet
        self.invaded[inlet] = True
        self.invader_volume[inlet] = self.volume[inlet]
        for t, q in self._neighbours(inlet):
            if not self.invaded[q]:
                self.candidates.add(t)
        self._refactor()

    @classmethod
    def from_state(cls, network: Network, state: DrainageState, **options) -> ReferenceDrainage:
        """The oracle of :meth:`DynamicDrainage.from_state`: an engine on ``network``
        continued from ``state``."""
        eng = cls(network, **options)
        trapped = np.asarray(state.trapped, dtype=bool)
        eng.invaded[:] = state.invaded
        eng.trapped[:] = trapped
        eng.invader_volume[:] = state.invader_volume
        eng._frozen = np.where(trapped, state.frozen, 0.0)
        eng._ground_value = np.where(trapped, eng._ground_scale, 0.0)
        eng.candidates = {int(t) for t in state.candidates}
        eng.open = {t for t in eng.candidates if state.is_open[t]}
        eng.pressure = np.asarray(state.pressure, dtype=float).copy()
        eng.time, eng.events, eng._owed = float(state.time), int(state.events), state.storage_owed
        eng._refactor()
        return eng

    def state(self) -> DrainageState:
        """The flow state to continue from (copies)."""
        cand = np.array(sorted(self.candidates), dtype=np.int64)
        is_open = np.zeros(self.network.n_throats, dtype=bool)
        is_open[list(self.open)] = True
        return DrainageState(
            invaded=self.invaded.copy(), trapped=self.trapped.copy(),
            invader_volume=self.invader_volume.copy(), frozen=self._frozen.copy(),
            pressure=self.pressure.copy(), candidates=cand, is_open=is_open,
            time=self.time, events=self.events, storage_owed=self._owed,
        )  # fmt: skip

    # -- geometry ------------------------------------------------------------
    def _set_radii(self, radius: FloatArray) -> None:
        r = np.asarray(radius, dtype=float)
        net = self.network
        self.radius = r.copy()
        self.entry = entry_pressure(r, self.gamma, self.theta)
        self.g_in = net.throat_share * conductance(r, net.throat_length, self.mu_in)
        self.g_def = net.throat_share * conductance(r, net.throat_length, self.mu_def)
        self._ground_scale = float(np.median(self.g_def))

    def update_radii(self, radius: FloatArray) -> None:
        """New throat radii (m): entry pressures and conductances follow."""
        self._set_radii(radius)
        self._refactor()

    def _neighbours(self, p: int):
        for k in range(self._indptr[p], self._indptr[p + 1]):
            yield int(self._thr[k]), int(self._nbrs[k])

    # -- matrix state ----------------------------------------------------------
    def _g_eff(self) -> FloatArray:
        """Effective conductance of every throat in the current state."""
        i, j = self.conns[:, 0], self.conns[:, 1]
        inv_i, inv_j = self.invaded[i], self.invaded[j]
        g = np.where(inv_i & inv_j, self.g_in, self.g_def)
        meniscus = inv_i ^ inv_j
        g[meniscus] = 0.0
        if self.open:
            o = np.fromiter(self.open, dtype=np.int64)
            g[o] = self.g_in[o]
        return g

    def _refactor(self) -> None:
        self._g_now = self._g_eff()
        self.solver.factor(self._g_now, self._ground_value)
        self._rebase(self.open)

    def _rebase(self, open_set: set[int]) -> None:
        self._open_base = set(open_set)
        self._base_sign = {t: (1.0 if self.invaded[self.conns[t, 0]] else -1.0) for t in open_set}
        self._static_version += 1

    def _set_g(self, t: int, value: float) -> None:
        if self._g_now[t] != value:
            self._g_now[t] = value
            self.solver.set_throat(t, value)

    def _static_rhs(self) -> tuple[int, dict[tuple[str, int], float]]:
        """Right-hand-side terms that change rarely: injection, trapped pores, and the
        menisci open when the base matrix was factorized."""
        if self._static_cache is not None and self._static_cache[0] == self._static_version:
            return self._static_cache
        terms = {("p", self.network.inlet): self.rate}
        for k in np.flatnonzero(self.trapped):
            terms[("p", int(k))] = self._ground_value[k] * self._frozen[k]
        for t in self._open_base:
            terms[("t", t)] = self._base_sign[t] * self.g_in[t] * self.entry[t]
        self._static_cache = (self._static_version, terms)
        return self._static_cache

    def _rhs(self, open_now: set[int]) -> dict[tuple[str, int], float]:
        """Meniscus terms of the right-hand side beyond the static ones: menisci
        opened (+) or closed (−) since the base was factorized."""
        rhs = {}
        for t in open_now.symmetric_difference(self._open_base):
            if t in open_now:
                rhs[("t", t)] = self._meniscus_coef(t)
            else:
                rhs[("t", t)] = -self._base_sign[t] * self.g_in[t] * self.entry[t]
        return rhs

    def _meniscus_coef(self, t: int) -> float:
        # u_t = e_c0 − e_c1; the meniscus pushes from the invaded end.
        sign = 1.0 if self.invaded[self.conns[t, 0]] else -1.0
        return sign * self.g_in[t] * self.entry[t]

    # -- the interval solve ------------------------------------------------------
    def _solve_interval(self) -> tuple[NDArray[np.int64], FloatArray, FloatArray, int]:
        """Active-set solve for the current state. Returns (candidate throats,
        their drive d = p_inv − p_def − Pc, pressures, iterations)."""
        cand = np.fromiter(sorted(self.candidates), dtype=np.int64, count=len(self.candidates))
        if cand.size == 0:
            raise FlowDidNotConverge(
                "no meniscus can move: the invading cluster is sealed (all its "
                "neighbours invaded or trapped) before breakthrough"
            )
        c0, c1 = self.conns[cand, 0], self.conns[cand, 1]
        inv_end = np.where(self.invaded[c0], c0, c1)
        def_end = np.where(self.invaded[c0], c1, c0)
        pc = self.entry[cand]
        g = self.g_in[cand]
        is_open = np.isin(cand, np.fromiter(self.open, dtype=np.int64, count=len(self.open)))
        if not is_open.any():
            d_prev = self.pressure[inv_end] - self.pressure[def_end] - pc
            is_open[int(np.argmax(d_prev))] = True
        pscale = float(pc.max())
        tol = 1e-10 * pscale
        seen: set[bytes] = set()
        static = self._static_rhs()
        nc = cand.size
        rows = np.concatenate([inv_end, def_end, [self.network.inlet]])
        for it in range(1, self.max_iterations + 1):
            target = np.where(is_open, g, 0.0)
            for n_ in np.flatnonzero(target != self._g_now[cand]):
                self._set_g(int(cand[n_]), float(target[n_]))
            open_now = set(cand[is_open].tolist())
            rhs = self._rhs(open_now)
            nf = self.solver.factorizations
            xr = self.solver.solve(rhs, static, rows)
            if self.solver.factorizations != nf:
                # The solver refactorized: measure later deltas against this open set.
                self._rebase(open_now)
                static = self._static_rhs()
            d = xr[:nc] - xr[nc : 2 * nc] - pc
            tol_it = tol + 1e-12 * float(np.abs(xr).max())
            close = is_open & (d < -tol_it)
            opening = ~is_open & (d > tol_it)
            if not close.any() and not opening.any():
                self.open = open_now
                x = self.solver.solve(self._rhs(open_now), self._static_rhs())
                return cand, d, x, it
            key = is_open.tobytes()
            seen.add(key)
            new = is_open.copy()
            new[close] = False
            new[opening] = True
            if new.tobytes() in seen or it > 8:
                # Guard against cycling: change only the most violated meniscus.
                new = is_open.copy()
                viol = np.where(close, -d, 0.0) + np.where(opening, d, 0.0)
                k = int(np.argmax(viol))
                new[k] = not new[k]
            if not new.any():
                new[int(np.argmax(d))] = True
            is_open = new
        raise FlowDidNotConverge(
            f"active-set solve did not converge in {self.max_iterations} iterations "
            f"(event {self.events + 1}, {cand.size} menisci)"
        )

    # -- stepping ------------------------------------------------------------------
    def step(self) -> FlowEvent:
        """Advance to the next pore-filling event."""
        if self.done:
            raise StopIteration("drainage already reached breakthrough")
        if self.solver.needs_refactor():
            self._refactor()
        cand, d, x, iters = self._solve_interval()
        self.pressure = np.where(self.trapped, self._frozen, x)
        self.total_iterations += iters
        open_mask = np.isin(cand, list(self.open))
        c0, c1 = self.conns[cand, 0], self.conns[cand, 1]
        def_end = np.where(self.invaded[c0], c1, c0)
        q = np.where(open_mask, self.g_in[cand] * np.maximum(d, 0.0), 0.0)
        inflow = np.zeros(self.network.n_pores)
        np.add.at(inflow, def_end, q)
        filling = np.flatnonzero(inflow > 0)
        if filling.size == 0:
            raise FlowDidNotConverge("no pore is filling although the solve converged")
        remaining = self.volume[filling] - self.invader_volume[filling]
        dts = remaining / inflow[filling]
        k = int(np.argmin(dts))
        dt = float(max(dts[k], 0.0))
        step_dt = self._settle(dt)
        pore = int(filling[k])
        self.invader_volume[filling] += inflow[filling] * dt
        self.invader_volume[pore] = self.volume[pore]
        self.time += step_dt
        self.events += 1
        inlet_p = float(x[self.network.inlet])
        trapped_now = self._invade(pore)
        bt = bool(self.network.outlets[pore])
        if bt:
            self.breakthrough = True
            self.done = True
        return FlowEvent(
            index=self.events,
            pore=pore,
            time=self.time,
            dt=step_dt,
            injected_volume=self.rate * self.time,
            inlet_pressure=inlet_p,
            saturation=float(self.invader_volume.sum() / self.total_volume),
            filling=int(filling.size),
            iterations=iters,
            newly_trapped=trapped_now,
            breakthrough=bt,
        )

    def _invade(self, pore: int) -> int:
        """Mark ``pore`` invaded and update menisci, conductances and trapping."""
        self.invaded[pore] = True
        free_neighbours = []
        for t, q in self._neighbours(pore):
            if self.invaded[q]:
                # Was a meniscus into ``pore``; now inside the invading cluster.
                self.candidates.discard(t)
                self.open.discard(t)
                self._set_g(t, float(self.g_in[t]))
            elif not self.trapped[q]:
                self.candidates.add(t)
                self._set_g(t, 0.0)
                free_neighbours.append(q)
        return self._trap_cut_off(free_neighbours)

    def _trap(self, pores: NDArray[np.int64]) -> int:
        self.trapped[pores] = True
        self._frozen[pores] = self.pressure[pores]
        for k in pores:
            k = int(k)
            self._ground_value[k] = self._ground_scale
            self.solver.set_ground(k, self._ground_scale)
            for t, q in self._neighbours(k):
                if self.invaded[q]:
                    self.candidates.discard(t)
                    self.open.discard(t)
                    self._set_g(t, 0.0)
        self._static_version += 1
        return int(pores.size)
