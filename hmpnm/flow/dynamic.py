"""Dynamic two-phase drainage at constant rate (MODEL.md §3–4): the stepper
over the compiled core (:mod:`hmpnm.flow._core`).

Pressures are gauge pressures (outlets at 0 Pa); SI units throughout.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..errors import CaseError, FlowDidNotConverge
from ..network import Network
from ..physics.pore import entry_pressure
from .stepper import DrainageState, FlowEvent, Stepper

FloatArray = NDArray[np.float64]

#: The dynamic engine resolves viscous pressure drops down to this fraction of the
#: capillary entry pressures (double precision, with the solves' conditioning).
RESOLVABLE_DROP = 1e-12


def _pi_r4(r: FloatArray) -> FloatArray:
    """π r⁴ as :func:`hmpnm.physics.pore.conductance` computes it (bitwise)."""
    return np.pi * r**4


class DynamicDrainage(Stepper):
    """Piston-like drainage at constant injection rate with capillary thresholds,
    viscous pressure drops in both fluids, and trapping (MODEL.md §3).

    A stepper: :meth:`step` advances to the next pore-filling event and returns
    it; :meth:`run` steps to breakthrough.  Pressures are constant between
    events, so each interval is solved exactly: an active-set solve decides
    which menisci move (those with p_i − p_j > Pc carry q = g (p_i − p_j − Pc)),
    then time advances until the first filling pore is full.
    :meth:`update_radii` changes throat radii (entry pressures, conductances)
    between steps, as mechanics does; :meth:`update_pore_volumes` the pore volumes.

    The inlet pore is full of invading fluid at t = 0: injected volume Q·t is
    the invaded volume less the inlet pore's.  Trapped pores keep the pressure
    they had when they were cut off.  The compiled core (``hmpnm.flow._core``)
    follows :class:`hmpnm.testing.ReferenceDrainage` step for step.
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
        factorization: str = "supernodal",
    ) -> None:
        from . import _core as core
        from ._cholesky import LaplacianCholesky
        from ._supernodal import supernodes

        if rate <= 0:
            raise CaseError(f"rate = {rate!r}: allowed range is (0, 1] m3_per_s")
        if factorization not in ("supernodal", "left-looking"):
            raise CaseError(
                f"factorization = {factorization!r}: allowed are 'supernodal', 'left-looking'"
            )
        self._core = core
        # What an engine on a rebuilt network is made with (continued_on).
        self._options = dict(
            interfacial_tension=interfacial_tension, invading_viscosity=invading_viscosity,
            defending_viscosity=defending_viscosity, rate=rate, contact_angle=contact_angle,
            max_rank=max_rank, max_iterations=max_iterations, conductance_tol=conductance_tol,
            factorization=factorization,
        )  # fmt: skip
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
        # A copy (update_pore_volumes changes it in place; the core reads it).
        self.volume = np.array(network.pore_volume, dtype=float)
        self.total_volume = float(self.volume.sum())
        self._net = core.Net(
            conns=conns, ends=ends, indptr=indptr, nbrs=nbrs, thr=thr, outlets=outlets,
            volume=self.volume,
        )  # fmt: skip

        chol = LaplacianCholesky(conns, n, outlets, network.pressure_order)
        sn = supernodes(chol._lp, chol._li, chol._parent)
        self._fac = core.Fac(
            lo_p=chol._lo_p, lo_i=chol._lo_i, off_slot=chol._lo_off_slot,
            diag_slot=chol._lo_diag_slot, inner=chol._inner, parent=chol._parent,
            lp=chol._lp, li=chol._li, lx=np.zeros(chol.nnz), perm=chol.perm,
            iperm=chol.iperm, rp=chol._rp, rk=chol._rk, rpos=chol._rpos, scratch=np.zeros(n),
            sn_ptr=sn.sn_ptr, up_ptr=sn.up_ptr, up_k=sn.up_k, up_a=sn.up_a, up_b=sn.up_b,
            relmap=np.zeros(n, dtype=np.int64), tmp=np.zeros(sn.tmp_size),
        )  # fmt: skip
        cap = int(max_rank)
        self._sol = core.Sol(
            W=np.zeros((n + 1, cap)),
            G=np.zeros((cap, cap)),
            ia_e=np.zeros(cap, dtype=np.int64),
            ja_e=np.zeros(cap, dtype=np.int64),
            kind_s=np.zeros(cap, dtype=np.int64),
            idx_s=np.zeros(cap, dtype=np.int64),
            cdel=np.zeros(cap),
            slot_t=-np.ones(nt, dtype=np.int64),
            slot_p=-np.ones(n, dtype=np.int64),
            g_base=np.zeros(nt),
            gr_base=np.zeros(n),
            ys=np.zeros(n + 1),
        )
        self._st = core.St(
            invaded=np.zeros(n, dtype=np.bool_),
            trapped=np.zeros(n, dtype=np.bool_),
            vol_in=np.zeros(n),
            frozen=np.zeros(n),
            ground=np.zeros(n),
            g_now=np.zeros(nt),
            is_open=np.zeros(nt, dtype=np.bool_),
            cand=np.zeros(nt, dtype=np.int64),
            cand_pos=-np.ones(nt, dtype=np.int64),
            entry=np.zeros(nt),
            g_in=np.zeros(nt),
            g_def=np.zeros(nt),
            coef=np.zeros(cap),
            yl=np.zeros(n + 1),
            work=np.zeros(n + 1),
            mark=-np.ones(n, dtype=np.int64),
            path=np.zeros(n, dtype=np.int64),
            col=np.zeros(n + 1),
            inflow=np.zeros(n),
            queue=np.zeros(n, dtype=np.int64),
            base_open=np.zeros(nt, dtype=np.bool_),
            base_sign=np.zeros(nt),
            base_list=np.zeros(nt, dtype=np.int64),
            in_a=np.zeros(n, dtype=np.bool_),
            in_f=np.zeros(n, dtype=np.bool_),
            f_list=np.zeros(n, dtype=np.int64),
            pend=np.zeros(n, dtype=np.int64),
        )
        st = self._st
        # The Python side's views of the state (the same arrays the core updates).
        self.invaded, self.trapped, self.invader_volume = st.invaded, st.trapped, st.vol_in
        self._frozen, self._ground, self._g_now = st.frozen, st.ground, st.g_now
        self._is_open, self._cand, self._cand_pos = st.is_open, st.cand, st.cand_pos
        self._entry, self._g_in, self._g_def, self._coef = st.entry, st.g_in, st.g_def, st.coef
        self._fs = core.Scalars()
        self._fs.rate = self.rate
        self._meta = core.Meta()
        self._meta.inlet = network.inlet
        self._meta.max_iterations = int(max_iterations)
        self._meta.left_looking = int(factorization == "left-looking")
        # The compiled kernels over these arrays (as structs: one pointer each).
        self._c = core.Core(self._net, self._fac, self._sol, st, self._meta, self._fs)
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
                self._c.add_candidate(int(thr[k]))
        # Denominators 8 μ L of physics.conductance, in its order of operations.
        length = np.asarray(network.throat_length, dtype=float)
        self._den_in = 8.0 * np.asarray(self.mu_in) * length
        self._den_def = 8.0 * np.asarray(self.mu_def) * length
        self._den_unit = 8.0 * np.asarray(1.0) * length
        self._conn_i, self._conn_j = conns[:, 0].copy(), conns[:, 1].copy()
        self._set_geometry(network.throat_radius if radius is None else radius)
        self._fs.stabilizer = float(np.median(self._g_def))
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

    @classmethod
    def from_state(cls, network: Network, state: DrainageState, **options) -> DynamicDrainage:
        """An engine on ``network`` that continues from ``state`` (its pores' and throats'
        invading volumes, trapped set, menisci, time and event count; ``options`` as
        the constructor's).  From an engine's own :meth:`state` it continues as that
        engine does after a refactorization (:meth:`update_radii` of its radii)."""
        eng = cls(network, **options)
        eng._resume(state)
        return eng

    def continued_on(self, network: Network, state: DrainageState) -> DynamicDrainage:
        """An engine with this one's fluids, rate and solver options on ``network`` (a
        rebuilt one), continued from ``state`` (:meth:`from_state`)."""
        return type(self).from_state(network, state, **self._options)

    def state(self) -> DrainageState:
        """The flow state to continue from (copies)."""
        nc = self._meta.n_cand
        return DrainageState(
            invaded=self.invaded.copy(), trapped=self.trapped.copy(),
            invader_volume=self.invader_volume.copy(), frozen=self._frozen.copy(),
            pressure=self.pressure.copy(), candidates=self._cand[:nc].copy(),
            is_open=self._is_open.copy(), time=self.time, events=self.events,
            storage_owed=self._owed,
        )  # fmt: skip

    def _resume(self, s: DrainageState) -> None:
        net = self.network
        n, nt = net.n_pores, net.n_throats
        inv, trp = np.asarray(s.invaded, dtype=bool), np.asarray(s.trapped, dtype=bool)
        vol = np.asarray(s.invader_volume, dtype=float)
        if inv.shape != (n,) or trp.shape != (n,) or vol.shape != (n,) or s.is_open.shape != (nt,):
            raise CaseError("flow state: its arrays do not match the network's pores and throats")
        if not inv[net.inlet] or np.any(inv & trp) or np.any(vol[inv] != self.volume[inv]):
            raise CaseError("flow state: the inlet must be invaded, invaded pores full and free")
        if np.any(vol < 0) or np.any(vol > self.volume):
            raise CaseError("flow state: an invading volume outside [0, the pore volume]")
        c = np.asarray(s.candidates, dtype=np.int64)
        ends = net.throat_conns[c]
        if np.any(inv[ends[:, 0]] == inv[ends[:, 1]]) or np.any(trp[ends[:, 0]] | trp[ends[:, 1]]):
            raise CaseError("flow state: a candidate meniscus not between invaded and free pores")
        self.invaded[:], self.trapped[:], self.invader_volume[:] = inv, trp, vol
        self._frozen[:] = np.where(trp, s.frozen, 0.0)
        self._ground[:] = np.where(trp, self._fs.stabilizer, 0.0)
        self._cand_pos[:] = -1
        self._meta.n_cand = 0
        for t in np.asarray(s.candidates, dtype=np.int64):
            self._c.add_candidate(int(t))
        self._is_open[:] = False
        cand = self._cand[: self._meta.n_cand]
        self._is_open[cand] = np.asarray(s.is_open, dtype=bool)[cand]
        self.pressure = np.asarray(s.pressure, dtype=float).copy()
        self._fs.time = float(s.time)
        self._meta.events = int(s.events)
        self._owed = float(s.storage_owed)
        self._set_geometry(self.radius)
        self._refactor()

    # -- geometry --------------------------------------------------------------------
    def _set_geometry(self, radius: FloatArray, pr4: FloatArray | None = None) -> None:
        """Radii, entry pressures and conductances; ``pr4`` (π r⁴) if the caller has it."""
        net = self.network
        r = np.asarray(radius, dtype=float)
        self.radius = r.copy()
        self._entry[:] = entry_pressure(r, self.gamma, self.theta)
        # Each fluid's own conductance(r, L, μ), not g_unit/μ: the low-Ca volume
        # balance (test_volume_conserved_1e9) is that sensitive to rounding.  The
        # same operations as physics.conductance, with π r⁴ taken once.
        pr4 = _pi_r4(r) if pr4 is None else pr4
        self._g_in[:] = net.throat_share * (pr4 / self._den_in)
        self._g_def[:] = net.throat_share * (pr4 / self._den_def)
        self._g_unit = pr4 / self._den_unit  # kept to measure later drift
        inv_i, inv_j = self.invaded[self._conn_i], self.invaded[self._conn_j]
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
        pr4 = _pi_r4(r)
        if self.conductance_tol > 0.0:
            drift = float(np.max(np.abs(pr4 / self._den_unit / self._g_factorized - 1.0)))
            if drift <= self.conductance_tol:
                self.radius = r.copy()
                self._entry[:] = entry_pressure(r, self.gamma, self.theta)
                self._meta.static_ok = 0
                self.lagged_updates += 1
                return
        self._set_geometry(r, pr4)
        if not self.done:
            # (after breakthrough no interval is solved again; the last event's state,
            # a defending cluster sealed at breakthrough, can leave the matrix singular)
            self._refactor()

    def _refactor(self) -> None:
        self._g_factorized = self._g_unit
        if not self._c.factor():
            raise FlowDidNotConverge("pressure matrix is not positive definite")

    # -- stepping ----------------------------------------------------------------------
    def _fail(self, status: int) -> None:
        core = self._core
        msg = {
            core.NO_MENISCUS: "no meniscus can move: the invading cluster is sealed "
            "(all its neighbours invaded or trapped) before breakthrough",
            core.NOT_CONVERGED: "active-set solve did not converge in "
            f"{self._meta.max_iterations} iterations (event {self.events + 1})",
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
        ev = self._c.step(self._dvec, self._pressure_buf, want_pressure)
        if ev.status not in (core.OK, core.BREAKTHROUGH):
            self._fail(ev.status)
        dt = ev.dt
        if self._owed != 0.0:  # storage of moving pore volumes (Stepper.update_pore_volumes)
            settled = self._settle(dt)
            self._fs.time += settled - dt
            dt = settled
        bt = ev.status == core.BREAKTHROUGH
        if want_pressure or bt:
            self.pressure = np.where(self.trapped, self._frozen, self._pressure_buf)
        if bt:
            self.done = self.breakthrough = True
        return FlowEvent(
            index=self.events,
            pore=int(ev.pore),
            time=self.time,
            dt=float(dt),
            injected_volume=self.rate * self.time,
            inlet_pressure=float(ev.inlet_pressure),
            saturation=float(self.invader_volume.sum() / self.total_volume),
            filling=int(ev.filling),
            iterations=int(ev.iterations),
            newly_trapped=int(ev.newly_trapped),
            breakthrough=bt,
        )

    def refresh_pressure(self) -> None:
        """:attr:`pressure` (Pa) of the current interval on the current radii, with no
        pore filled: the fluid's answer to grains that moved within an event."""
        if self.done:
            return
        status = self._c.pressure_now(self._dvec, self._pressure_buf)
        if status == self._core.NOT_CONVERGED:
            # Woodbury terms of conductances far from the base's (throats opened many
            # times wider) can leave the active set cycling: once more on a fresh base
            self._refactor()
            status = self._c.pressure_now(self._dvec, self._pressure_buf)
        if status != self._core.OK:
            self._fail(status)
        self.pressure = np.where(self.trapped, self._frozen, self._pressure_buf)

    def run(self, max_events: int | None = None) -> list[FlowEvent]:
        """Step until breakthrough (or ``max_events``); return the events.  Runs in
        compiled code; :attr:`pressure` is the last interval's field."""
        if self._owed != 0.0:  # storage to settle event by event: the Python loop
            return Stepper.run(self, max_events)
        core = self._core
        limit = self.network.n_pores if max_events is None else int(max_events)
        rec = self._c.run(self._dvec, self._pressure_buf, limit)
        k = rec.status.size
        first = self.events - k + 1
        out = []
        for e in range(k):
            status = int(rec.status[e])
            if status not in (core.OK, core.BREAKTHROUGH):
                self._fail(status)
            out.append(
                FlowEvent(
                    index=first + e,
                    pore=int(rec.pore[e]),
                    time=float(rec.time[e]),
                    dt=float(rec.dt[e]),
                    injected_volume=self.rate * float(rec.time[e]),
                    inlet_pressure=float(rec.inlet_pressure[e]),
                    saturation=float(rec.invaded_volume[e] / self.total_volume),
                    filling=int(rec.filling[e]),
                    iterations=int(rec.iterations[e]),
                    newly_trapped=int(rec.newly_trapped[e]),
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
        return self._fs.time

    @property
    def events(self) -> int:
        return self._meta.events

    @property
    def total_iterations(self) -> int:
        return self._meta.iterations

    @property
    def factorizations(self) -> int:
        return self._meta.factorizations

    @property
    def columns(self) -> int:
        return self._meta.columns

    @property
    def open_menisci(self) -> NDArray[np.int64]:
        cand = self._cand[: self._meta.n_cand]
        return np.sort(cand[self._is_open[cand]])
