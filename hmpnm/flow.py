"""Flow on the pore network (MODEL.md §2–4): single-phase solves, quasi-static
invasion percolation with trapping, and dynamic two-phase drainage at constant rate.

Pressures are gauge pressures (outlets at 0 Pa); SI units throughout.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse.linalg as spla
from numpy.typing import NDArray

from . import _kernels as kern
from .errors import CaseError, FlowDidNotConverge
from .linsolve import DirectSolver, LowRankSolver, laplacian
from .network import Network
from .physics import conductance, entry_pressure

FloatArray = NDArray[np.float64]

#: The dynamic engine resolves viscous pressure drops down to this fraction of the
#: capillary entry pressures (double precision, with the solves' conditioning).
RESOLVABLE_DROP = 1e-12


# ---------------------------------------------------------------------------
# single-phase flow
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class SinglePhase:
    """A single-phase solution: pore pressures (Pa) and throat flows (m³/s, from
    the throat's first pore to its second)."""

    pressure: FloatArray
    throat_flow: FloatArray
    conductance: FloatArray


def throat_conductance(network: Network, viscosity: float, radius: FloatArray | None = None):
    """Conductance of every throat for one fluid, with the mirror-line shares, m³/(s·Pa)."""
    r = network.throat_radius if radius is None else radius
    return network.throat_share * conductance(r, network.throat_length, viscosity)


def _solve_held(
    conns: NDArray[np.int64], g: FloatArray, held: NDArray[np.bool_], b: FloatArray
) -> FloatArray:
    """Pore pressures of the Laplacian with conductances g: b holds the injected flow
    (m³/s) at free pores and the pressure (Pa) at ``held`` ones."""
    b = b.copy()
    i, j = conns.T
    # Move the held pressures to the right-hand side of their free neighbours.
    for a_, c_ in ((i, j), (j, i)):
        hit = held[a_] & ~held[c_]
        np.add.at(b, c_[hit], g[hit] * b[a_[hit]])
    return spla.spsolve(laplacian(conns, g, len(held), held), b)


def single_phase(
    network: Network,
    viscosity: float,
    rate: float | None = None,
    inlet_pressure: float | None = None,
    radius: FloatArray | None = None,
) -> SinglePhase:
    """Steady single-phase flow from the inlet pore to the outlets (p = 0).

    Give either the injection ``rate`` (m³/s) or the ``inlet_pressure`` (Pa).
    """
    if (rate is None) == (inlet_pressure is None):
        raise CaseError("single_phase: give exactly one of rate or inlet_pressure")
    g = throat_conductance(network, viscosity, radius)
    dirichlet = network.outlets.copy()
    b = np.zeros(network.n_pores)
    if rate is not None:
        b[network.inlet] = rate
    else:
        dirichlet[network.inlet] = True
        b[network.inlet] = inlet_pressure
    p = _solve_held(network.throat_conns, g, dirichlet, b)
    i, j = network.throat_conns.T
    return SinglePhase(pressure=p, throat_flow=g * (p[i] - p[j]), conductance=g)


def permeability(network: Network, radius: FloatArray | None = None) -> float:
    """Intrinsic permeability k of the lattice, m², from a linear single-phase solve.

    Pressure Δp on the left column of pores, 0 on the right column, no flow
    through the top and bottom; k = Q μ L / (A Δp) with L the distance between
    the two columns' centres and A = (n d)·(2a) the cross-section.
    """
    n, d, a = network.n, network.spacing, network.grain_radius
    mu = 1.0
    r = network.throat_radius if radius is None else radius
    g = conductance(r, network.throat_length, mu)  # whole throats: a slab, not a quadrant
    cols = np.arange(network.n_pores) % n
    dirichlet = (cols == 0) | (cols == n - 1)
    dp = 1.0
    b = np.where(cols == 0, dp, 0.0)
    p = _solve_held(network.throat_conns, g, dirichlet, b)
    i, j = network.throat_conns.T
    left = cols[i] == 0
    q = float(np.sum(g[left] * (p[i[left]] - p[j[left]])))
    length = (n - 1) * d
    area = n * d * 2.0 * a
    return q * mu * length / (area * dp)


# ---------------------------------------------------------------------------
# quasi-static invasion percolation
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class InvasionResult:
    """Quasi-static drainage from the inlet (invasion percolation)."""

    pore_step: NDArray[np.int64]
    """Step at which each pore was invaded (inlet 0); −1 for never invaded (trapped)."""
    trapped: NDArray[np.bool_]
    """Pores of defending clusters cut off from every outlet."""
    order: NDArray[np.int64]
    """Pores in invasion order (trapped ones left out), inlet first."""
    entry_pressure: FloatArray
    """Entry pressure overcome at each step of ``order``, Pa (0 for the inlet)."""
    breakthrough_step: int
    """Step at which the first outlet pore was invaded."""
    breakthrough_saturation: float
    """Invaded pore volume over total pore volume at breakthrough (outlets included)."""

    def pores_until_breakthrough(self) -> NDArray[np.int64]:
        """Invaded pores in order up to and including the breakthrough step."""
        return self.order[self.pore_step[self.order] <= self.breakthrough_step]


def invasion_percolation(
    network: Network,
    interfacial_tension: float = 0.072,
    contact_angle: float = 0.0,
    radius: FloatArray | None = None,
    entry: FloatArray | None = None,
    trapping: bool = True,
) -> InvasionResult:
    """Invasion percolation with trapping from the inlet pore (MODEL.md §3).

    Each step invades, through the accessible throat of lowest entry pressure
    2γ cosθ / r (or the given ``entry`` pressures, Pa), the pore behind it.
    Pores whose defending cluster has no path to an outlet are trapped and
    never invaded.  Ties go to the lower throat index.
    """
    if entry is None:
        r = network.throat_radius if radius is None else radius
        entry = entry_pressure(r, interfacial_tension, contact_angle)
    entry = np.ascontiguousarray(entry, dtype=float)
    indptr, nbrs, thr = network.adjacency
    pore_step, entry_at, order = kern.ip_sequence(
        entry, network.throat_conns, indptr, thr, network.inlet
    )
    if trapping:
        trapped = kern.trapped_from_sequence(pore_step, indptr, nbrs, network.outlets)
    else:
        trapped = np.zeros(network.n_pores, dtype=bool)
    keep = ~trapped[order]
    order_kept = order[keep]
    entry_kept = entry_at[keep]
    step = -np.ones(network.n_pores, dtype=np.int64)
    step[order_kept] = np.arange(order_kept.size)
    out_steps = step[network.outlets & (step >= 0)]
    bt = int(out_steps.min()) if out_steps.size else -1
    vol = network.pore_volume
    sat = float(vol[order_kept[: bt + 1]].sum() / vol.sum()) if bt >= 0 else float("nan")
    return InvasionResult(
        pore_step=step,
        trapped=trapped,
        order=order_kept,
        entry_pressure=entry_kept,
        breakthrough_step=bt,
        breakthrough_saturation=sat,
    )


# ---------------------------------------------------------------------------
# dynamic two-phase drainage at constant rate
# ---------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class FlowEvent:
    """One pore-filling event of the dynamic engine."""

    index: int
    """Events so far (1 for the first filled pore)."""
    pore: int
    """The pore that became full of invading fluid."""
    time: float
    """Time since injection started, s."""
    dt: float
    """Time since the previous event, s."""
    injected_volume: float
    """Q·t, m³."""
    inlet_pressure: float
    """Pressure of the inlet pore during the interval that ended here, Pa."""
    saturation: float
    """Invading-fluid volume over total pore volume (inlet pore included)."""
    filling: int
    """Pores that were filling during the interval."""
    iterations: int
    """Active-set iterations of the interval's pressure solve."""
    newly_trapped: int
    """Pores trapped by this event."""
    breakthrough: bool
    """The filled pore is an outlet: the invading fluid has percolated."""


class _Views:
    """Views shared by the drainage steppers (they keep invader_volume, volume,
    invaded, trapped and network; the Python ones also the adjacency _indptr,
    _nbrs, _mark, _stamp and a ``_trap(pores)`` method)."""

    def run(self, max_events: int | None = None) -> list[FlowEvent]:
        """Step until breakthrough (or ``max_events``); return the events."""
        out = []
        while not self.done and (max_events is None or len(out) < max_events):
            out.append(self.step())
        return out

    @property
    def saturation(self) -> FloatArray:
        """Invading-fluid saturation of each pore."""
        return self.invader_volume / self.volume

    @property
    def invaded_volume(self) -> float:
        return float(self.invader_volume.sum())

    def _trap_cut_off(self, free: list[int]) -> int:
        """Trap (``self._trap``) every defending cluster next to the just-invaded pore
        (``free``: its defending neighbours) that no longer reaches an outlet;
        returns the number of pores trapped.  One neighbour alone cannot be cut off."""
        trapped = 0
        if len(free) < 2:
            return trapped
        blocked = self.invaded | self.trapped
        for q in free:
            if self.trapped[q]:  # trapped with an earlier neighbour's cluster
                continue
            self._stamp += 1
            reached, visited = kern.search_cluster(
                q, blocked, self.network.outlets, self._indptr, self._nbrs, self._mark, self._stamp
            )
            if not reached:
                trapped += self._trap(visited)
        return trapped

    def pore_status(self) -> NDArray[np.int8]:
        """0 defending, 1 filling, 2 invaded, 3 trapped (defending or partly filled)."""
        s = np.zeros(self.network.n_pores, dtype=np.int8)
        s[(self.invader_volume > 0) & ~self.invaded] = 1
        s[self.invaded] = 2
        s[self.trapped] = 3
        return s


class ReferenceDrainage(_Views):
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
        pore = int(filling[k])
        self.invader_volume[filling] += inflow[filling] * dt
        self.invader_volume[pore] = self.volume[pore]
        self.time += dt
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
            dt=dt,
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


class DynamicDrainage(_Views):
    """Piston-like drainage at constant injection rate with capillary thresholds,
    viscous pressure drops in both fluids, and trapping (MODEL.md §3).

    A stepper: :meth:`step` advances to the next pore-filling event and returns
    it; :meth:`run` steps to breakthrough.  Pressures are constant between
    events, so each interval is solved exactly: an active-set solve decides
    which menisci move (those with p_i − p_j > Pc carry q = g (p_i − p_j − Pc)),
    then time advances until the first filling pore is full.
    :meth:`update_radii` changes throat radii (entry pressures, conductances)
    between steps, as mechanics does.

    The inlet pore is full of invading fluid at t = 0: injected volume Q·t is
    the invaded volume less the inlet pore's.  Trapped pores keep the pressure
    they had when they were cut off.  The compiled core (``hmpnm._drainage``)
    follows :class:`ReferenceDrainage` step for step.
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
        max_rank: int = 96,
        max_iterations: int = 200,
        conductance_tol: float = 0.0,
    ) -> None:
        from . import _drainage as core
        from ._cholesky import LaplacianCholesky

        if rate <= 0:
            raise CaseError(f"rate = {rate!r}: allowed range is (0, 1] m3_per_s")
        self._core = core
        self.conductance_tol = float(conductance_tol)
        self.lagged_updates = 0
        self.network = network
        self.gamma = float(interfacial_tension)
        self.theta = float(contact_angle)
        self.mu_in = float(invading_viscosity)
        self.mu_def = float(defending_viscosity)
        self.rate = float(rate)
        n, nt = network.n_pores, network.n_throats
        conns = np.ascontiguousarray(network.throat_conns, dtype=np.int64)
        outlets = np.ascontiguousarray(network.outlets, dtype=np.bool_)
        ends = conns.copy()
        ends[outlets[ends]] = n
        indptr, nbrs, thr = network.adjacency
        self.volume = np.ascontiguousarray(network.pore_volume, dtype=float)
        self.total_volume = float(self.volume.sum())
        self._net = (conns, ends, indptr, nbrs, thr, outlets, self.volume)

        chol = LaplacianCholesky(conns, n, outlets, network.pressure_order)
        nnz = chol.nnz
        self._fac = (
            chol._lo_p, chol._lo_i, chol._lo_off_slot, chol._lo_diag_slot, chol._inner,
            chol._parent, chol._lp, chol._li, np.zeros(nnz), chol.perm, chol.iperm,
            chol._rp, chol._rk, chol._rpos, np.zeros(n),
        )  # fmt: skip
        cap = int(max_rank)
        self._sol = (
            np.zeros((n + 1, cap)),  # W
            np.zeros((cap, cap)),  # G
            np.zeros(cap, dtype=np.int64),  # ia_e
            np.zeros(cap, dtype=np.int64),  # ja_e
            np.zeros(cap, dtype=np.int64),  # kind_s
            np.zeros(cap, dtype=np.int64),  # idx_s
            np.zeros(cap),  # cdel
            -np.ones(nt, dtype=np.int64),  # slot_t
            -np.ones(n, dtype=np.int64),  # slot_p
            np.zeros(nt),  # g_base
            np.zeros(n),  # gr_base
            np.zeros(n + 1),  # ys
        )
        self.invaded = np.zeros(n, dtype=np.bool_)
        self.trapped = np.zeros(n, dtype=np.bool_)
        self.invader_volume = np.zeros(n)
        self._frozen = np.zeros(n)
        self._ground = np.zeros(n)
        self._g_now = np.zeros(nt)
        self._is_open = np.zeros(nt, dtype=np.bool_)
        self._cand = np.zeros(nt, dtype=np.int64)
        self._cand_pos = -np.ones(nt, dtype=np.int64)
        self._entry = np.zeros(nt)
        self._g_in = np.zeros(nt)
        self._g_def = np.zeros(nt)
        self._coef = np.zeros(cap)
        self._st = (
            self.invaded,
            self.trapped,
            self.invader_volume,
            self._frozen,
            self._ground,
            self._g_now,
            self._is_open,
            self._cand,
            self._cand_pos,
            self._entry,
            self._g_in,
            self._g_def,
            self._coef,
            np.zeros(n + 1),
            np.zeros(n + 1),
            -np.ones(n, dtype=np.int64),
            np.zeros(n, dtype=np.int64),
            np.zeros(n + 1),
            np.zeros(n),
            np.zeros(n, dtype=np.int64),
            np.zeros(nt, dtype=np.bool_),
            np.zeros(nt),
            np.zeros(nt, dtype=np.int64),
            np.zeros(n, dtype=np.bool_),
            np.zeros(n, dtype=np.bool_),
            np.zeros(n, dtype=np.int64),
        )
        self._fs = np.zeros(core.F_LEN)
        self._fs[core.F_RATE] = self.rate
        self._meta = np.zeros(core.M_LEN, dtype=np.int64)
        self._meta[core.M_INLET] = network.inlet
        self._meta[core.M_MAXIT] = int(max_iterations)
        self._dvec = np.zeros(nt)
        self.pressure = np.zeros(n)
        self._pressure_buf = np.zeros(n)
        self.done = False
        self.breakthrough = False

        inlet = network.inlet
        self.invaded[inlet] = True
        self.invader_volume[inlet] = self.volume[inlet]
        for k in range(indptr[inlet], indptr[inlet + 1]):
            if not self.invaded[nbrs[k]]:
                core._cand_add(int(thr[k]), self._cand, self._cand_pos, self._meta)
        self._set_geometry(network.throat_radius if radius is None else radius)
        self._fs[core.F_STAB] = float(np.median(self._g_def))
        # Below this the viscous pressure drops are lost in the round-off of the
        # capillary pressures; the limit the engine tends to is invasion percolation.
        drop = self.rate / float(np.median(self._g_in))
        pc = float(np.median(self._entry))
        if drop < RESOLVABLE_DROP * pc:
            raise CaseError(
                f"rate = {rate:g} m3/s: viscous pressure drops (~{drop:.2g} Pa) are below the "
                f"round-off of the capillary ones (~{pc:.3g} Pa); use flow_mode = "
                "'quasi-static' (invasion percolation, the limit this rate tends to)"
            )
        self._refactor()

    # -- geometry --------------------------------------------------------------------
    def _set_geometry(self, radius: FloatArray, g_unit: FloatArray | None = None) -> None:
        """Radii, entry pressures and conductances; ``g_unit`` (the conductance at
        unit viscosity, kept to measure later drift) if the caller has it."""
        net = self.network
        r = np.asarray(radius, dtype=float)
        self.radius = r.copy()
        self._entry[:] = entry_pressure(r, self.gamma, self.theta)
        # Each fluid's own conductance(r, L, μ), not g_unit/μ: the low-Ca volume
        # balance (test_volume_conserved_1e9) is that sensitive to rounding.
        self._g_in[:] = net.throat_share * conductance(r, net.throat_length, self.mu_in)
        self._g_def[:] = net.throat_share * conductance(r, net.throat_length, self.mu_def)
        self._g_unit = conductance(r, net.throat_length, 1.0) if g_unit is None else g_unit
        i, j = net.throat_conns[:, 0], net.throat_conns[:, 1]
        inv_i, inv_j = self.invaded[i], self.invaded[j]
        g = np.where(inv_i & inv_j, self._g_in, self._g_def)
        men = inv_i ^ inv_j
        g[men] = np.where(self._is_open[men], self._g_in[men], 0.0)
        self._g_now[:] = g

    @property
    def entry(self) -> FloatArray:
        """Entry pressure of every throat, Pa."""
        return self._entry

    def update_radii(self, radius: FloatArray) -> None:
        """New throat radii (m): entry pressures follow at once; conductances too,
        unless every one of them is within ``conductance_tol`` (relative) of the
        values last factorized, in which case those are kept (exact when 0)."""
        r = np.asarray(radius, dtype=float)
        g = conductance(r, self.network.throat_length, 1.0)
        if self.conductance_tol > 0.0:
            drift = float(np.max(np.abs(g / self._g_factorized - 1.0)))
            if drift <= self.conductance_tol:
                self.radius = r.copy()
                self._entry[:] = entry_pressure(r, self.gamma, self.theta)
                self._meta[self._core.M_STATIC_OK] = 0
                self.lagged_updates += 1
                return
        self._set_geometry(r, g)
        self._refactor()

    def _refactor(self) -> None:
        self._g_factorized = self._g_unit
        if not self._core.factor(self._net, self._fac, self._sol, self._st, self._fs, self._meta):
            raise FlowDidNotConverge("pressure matrix is not positive definite")

    # -- stepping ----------------------------------------------------------------------
    def _fail(self, status: int) -> None:
        core = self._core
        msg = {
            core.NO_MENISCUS: "no meniscus can move: the invading cluster is sealed "
            "(all its neighbours invaded or trapped) before breakthrough",
            core.NOT_CONVERGED: "active-set solve did not converge in "
            f"{self._meta[core.M_MAXIT]} iterations (event {self.events + 1})",
            core.NOT_SPD: "pressure matrix is not positive definite",
            core.NO_FILLING: "no pore is filling although the solve converged",
        }[status]
        raise FlowDidNotConverge(msg)

    def step(self, want_pressure: bool = True) -> FlowEvent:
        """Advance to the next pore-filling event.  With ``want_pressure`` (default)
        :attr:`pressure` is the field of the interval that just ended."""
        if self.done:
            raise StopIteration("drainage already reached breakthrough")
        core = self._core
        status, pore, dt, p_in, nfill, iters, ntr = core.step(
            self._net,
            self._fac,
            self._sol,
            self._st,
            self._fs,
            self._meta,
            self._dvec,
            self._pressure_buf,
            want_pressure,
        )
        if status not in (core.OK, core.BREAKTHROUGH):
            self._fail(status)
        bt = status == core.BREAKTHROUGH
        if want_pressure or bt:
            self.pressure = np.where(self.trapped, self._frozen, self._pressure_buf)
        if bt:
            self.done = self.breakthrough = True
        return FlowEvent(
            index=self.events,
            pore=int(pore),
            time=self.time,
            dt=float(dt),
            injected_volume=self.rate * self.time,
            inlet_pressure=float(p_in),
            saturation=float(self.invader_volume.sum() / self.total_volume),
            filling=int(nfill),
            iterations=int(iters),
            newly_trapped=int(ntr),
            breakthrough=bt,
        )

    def run(self, max_events: int | None = None) -> list[FlowEvent]:
        """Step until breakthrough (or ``max_events``); return the events.  Runs in
        compiled code; :attr:`pressure` is the last interval's field."""
        core = self._core
        limit = self.network.n_pores if max_events is None else int(max_events)
        rec_i = np.zeros((limit, 5), dtype=np.int64)
        rec_f = np.zeros((limit, 4))
        k = core.run(
            self._net,
            self._fac,
            self._sol,
            self._st,
            self._fs,
            self._meta,
            self._dvec,
            self._pressure_buf,
            limit,
            rec_i,
            rec_f,
        )
        first = self.events - k + 1
        out = []
        for e in range(k):
            status = int(rec_i[e, 0])
            if status not in (core.OK, core.BREAKTHROUGH):
                self._fail(status)
            out.append(
                FlowEvent(
                    index=first + e,
                    pore=int(rec_i[e, 1]),
                    time=float(rec_f[e, 1]),
                    dt=float(rec_f[e, 0]),
                    injected_volume=self.rate * float(rec_f[e, 1]),
                    inlet_pressure=float(rec_f[e, 2]),
                    saturation=float(rec_f[e, 3] / self.total_volume),
                    filling=int(rec_i[e, 2]),
                    iterations=int(rec_i[e, 3]),
                    newly_trapped=int(rec_i[e, 4]),
                    breakthrough=status == core.BREAKTHROUGH,
                )
            )
            if status == core.BREAKTHROUGH:
                self.done = self.breakthrough = True
                self.pressure = np.where(self.trapped, self._frozen, self._pressure_buf)
        return out

    # -- views -------------------------------------------------------------------------
    @property
    def time(self) -> float:
        return float(self._fs[self._core.F_TIME])

    @property
    def events(self) -> int:
        return int(self._meta[self._core.M_EVENTS])

    @property
    def total_iterations(self) -> int:
        return int(self._meta[self._core.M_ITERS])

    @property
    def factorizations(self) -> int:
        return int(self._meta[self._core.M_FACTORS])

    @property
    def columns(self) -> int:
        return int(self._meta[self._core.M_COLUMNS])

    @property
    def open_menisci(self) -> NDArray[np.int64]:
        nc = int(self._meta[self._core.M_NCAND])
        cand = self._cand[:nc]
        return np.sort(cand[self._is_open[cand]])


class QuasiStaticDrainage(_Views):
    """Invasion percolation one pore per step, with trapping, as a stepper for coupled
    runs: each step invades through the accessible throat of lowest *current* entry
    pressure, so radii changed by mechanics between steps are honoured.

    The invading cluster is at the entry pressure just overcome, the defending fluid
    at 0 (connected to the outlets), trapped pores at the pressure they were cut off
    with.  There is no time in this mode: events carry the time the injected
    volume would take at ``rate`` (m³/s), for histories.
    """

    def __init__(
        self,
        network: Network,
        *,
        interfacial_tension: float,
        rate: float,
        contact_angle: float = 0.0,
        radius: FloatArray | None = None,
    ) -> None:
        self.network = network
        self.gamma = float(interfacial_tension)
        self.theta = float(contact_angle)
        self.rate = float(rate)
        n = network.n_pores
        self._indptr, self._nbrs, self._thr = network.adjacency
        self.volume = network.pore_volume.astype(float)
        self.total_volume = float(self.volume.sum())
        self.invaded = np.zeros(n, dtype=bool)
        self.trapped = np.zeros(n, dtype=bool)
        self.invader_volume = np.zeros(n)
        self.pressure = np.zeros(n)
        self._cand = np.zeros(network.n_throats, dtype=bool)
        self._mark = np.zeros(n, dtype=np.int64)
        self._stamp = 0
        self.events = 0
        self.time = 0.0
        self.total_iterations = 0
        self.done = False
        self.breakthrough = False
        self.update_radii(network.throat_radius if radius is None else radius)
        self._invade(network.inlet)

    def update_radii(self, radius: FloatArray) -> None:
        """New throat radii (m): entry pressures follow."""
        self.radius = np.asarray(radius, dtype=float).copy()
        self.entry = entry_pressure(self.radius, self.gamma, self.theta)

    def _invade(self, pore: int) -> int:
        self.invaded[pore] = True
        self.invader_volume[pore] = self.volume[pore]
        free = []
        for k in range(self._indptr[pore], self._indptr[pore + 1]):
            t, q = int(self._thr[k]), int(self._nbrs[k])
            if self.invaded[q]:
                self._cand[t] = False
            elif not self.trapped[q]:
                self._cand[t] = True
                free.append(q)
        return self._trap_cut_off(free)

    def _trap(self, pores: NDArray[np.int64]) -> int:
        self.trapped[pores] = True
        for p in pores:
            for k in range(self._indptr[p], self._indptr[p + 1]):
                self._cand[self._thr[k]] = False
        return int(pores.size)

    def step(self, want_pressure: bool = True) -> FlowEvent:
        """Invade the next pore."""
        if self.done:
            raise StopIteration("drainage already reached breakthrough")
        cand = np.flatnonzero(self._cand)
        if cand.size == 0:
            raise FlowDidNotConverge("no accessible throat: the invading cluster is sealed")
        t = int(cand[np.argmin(self.entry[cand])])
        a, b = self.network.throat_conns[t]
        pore = int(b if self.invaded[a] else a)
        pc = float(self.entry[t])
        dt = self.volume[pore] / self.rate
        self.time += dt
        self.events += 1
        trapped = self._invade(pore)
        self.pressure = np.where(self.invaded, pc, np.where(self.trapped, self.pressure, 0.0))
        bt = bool(self.network.outlets[pore])
        if bt:
            self.done = self.breakthrough = True
        return FlowEvent(
            index=self.events,
            pore=pore,
            time=self.time,
            dt=dt,
            injected_volume=self.rate * self.time,
            inlet_pressure=pc,
            saturation=float(self.invader_volume.sum() / self.total_volume),
            filling=0,
            iterations=0,
            newly_trapped=trapped,
            breakthrough=bt,
        )
