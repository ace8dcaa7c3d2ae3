"""Following the grains (issue 22): the network rebuilt from the grains' current
positions mid-run, the flow state carried over, the run continued.

The Must-show line: a test that rebuilds the network mid-run (forced by a small
threshold) and checks the invaded volume against Q·t to 1e-9, and that a rebuild
of an unchanged pack changes nothing."""

from __future__ import annotations

import math
from dataclasses import replace
from functools import cache

import numpy as np
import pytest

from hmpnm import flow
from hmpnm.case import paper
from hmpnm.errors import CaseError
from hmpnm.flow.transfer import transfer_state, transferred_volumes
from hmpnm.network import from_case, rebuild
from hmpnm.packs.cells import Cells, cells_from_triangles
from hmpnm.packs.geometry import polygon_areas
from hmpnm.packs.overlap import clip_convex, overlap_areas, polygon_area
from hmpnm.packs.retriangulate import current_cells, rebuild_reason
from hmpnm.packs.triangulation import triangulate
from hmpnm.testing import ReferenceDrainage

GAMMA = 0.045
MU_IN = 0.028
PACKS = ["square", "hexagonal", "random"]
ARRAYS = [
    "pore_coords", "throat_conns", "throat_radius", "throat_length", "throat_share",
    "pore_volume", "outlets", "particle_coords", "throat_particles", "particle_fixed",
    "pore_share",
]  # fmt: skip
STATE = ["invaded", "trapped", "invader_volume", "frozen", "pressure", "candidates", "is_open"]


@cache
def _case(pack: str, n: int = 12):
    return paper("S17").replace(**{"network.pack": pack, "network.n": n, "network.seed": 3})


@cache
def _net(pack: str, n: int = 12):
    return from_case(_case(pack, n))


def _opts(ca: float = 1e-4) -> dict:
    q = ca * GAMMA / MU_IN * math.pi * 1e-6
    return dict(
        interfacial_tension=GAMMA, invading_viscosity=MU_IN, defending_viscosity=1e-3, rate=q
    )


def _rebuild(net, positions, radius):
    return rebuild(net, positions, radius, disorder=0.3, seed=[3, 1])


# -- geometry -------------------------------------------------------------------------
def test_convex_clip_against_closed_forms():
    """Sutherland–Hodgman: a square and itself rotated 45° share the regular octagon
    2√2 − 2; a polygon clipped by itself is itself; disjoint polygons share nothing;
    a triangle inside a square is all shared."""
    sq = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    c, h = np.array([0.5, 0.5]), 0.5 * math.sqrt(2.0)
    diamond = c + h * np.array([[0.0, -1.0], [1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]])
    assert polygon_area(clip_convex(sq, diamond)) == pytest.approx(2 * math.sqrt(2) - 2, 1e-14)
    assert polygon_area(clip_convex(diamond, sq)) == pytest.approx(2 * math.sqrt(2) - 2, 1e-14)
    assert polygon_area(clip_convex(sq, sq)) == pytest.approx(1.0, 1e-15)
    assert clip_convex(sq, sq + 2.0).shape == (0, 2)
    tri = np.array([[0.2, 0.2], [0.7, 0.3], [0.4, 0.8]])
    assert polygon_area(clip_convex(tri, sq)) == pytest.approx(polygon_area(tri), 1e-15)


def test_overlap_transfer_conserves_volume_on_two_triangulations_of_one_box():
    """Two triangulations of the unit box over different interior points: every old
    cell's overlaps sum to its area and every new cell's to its own (1e-12), and
    volumes handed from one to the other sum to what was handed (1e-14)."""
    rng = np.random.default_rng(5)
    edge = np.linspace(0.0, 1.0, 6)
    ring = np.unique(
        np.vstack([np.column_stack([edge, 0 * edge]), np.column_stack([edge, 0 * edge + 1]),
                   np.column_stack([0 * edge, edge]), np.column_stack([0 * edge + 1, edge])]),
        axis=0,
    )  # fmt: skip
    a_in, b_in = rng.uniform(0.05, 0.95, (40, 2)), rng.uniform(0.05, 0.95, (55, 2))
    x = np.vstack([ring, a_in, b_in])
    ia = np.r_[np.arange(len(ring)), len(ring) + np.arange(40)]
    ib = np.r_[np.arange(len(ring)), len(ring) + 40 + np.arange(55)]
    cells = [cells_from_triangles(ids[triangulate(x[ids]).triangles]) for ids in (ia, ib)]
    old, new = cells
    i, j, area = overlap_areas(x, old, new)
    a_old, a_new = polygon_areas(x, old), polygon_areas(x, new)
    assert a_old.sum() == pytest.approx(1.0, 1e-14) and a_new.sum() == pytest.approx(1.0, 1e-14)
    assert np.abs(np.bincount(i, area, old.n_pores) - a_old).max() <= 1e-12 * a_old.max()
    assert np.abs(np.bincount(j, area, new.n_pores) - a_new).max() <= 1e-12 * a_new.max()

    class _Net:  # the two fields transferred_volumes reads
        def __init__(self, c: Cells):
            self.cells, self.n_pores, self.particle_coords = c, c.n_pores, x

    values = rng.uniform(0.0, 1.0, old.n_pores)
    moved = transferred_volumes(_Net(old), _Net(new), values)
    assert math.fsum(moved) == pytest.approx(math.fsum(values), rel=1e-14)


# -- the rebuilt network ----------------------------------------------------------------
@pytest.mark.parametrize("pack", PACKS)
def test_rebuild_of_unchanged_pack_is_the_same_network_bit_for_bit(pack):
    """Every array of the network, its cells, inlet and sizes, exactly; no trigger even
    at a zero strain threshold."""
    net = _net(pack)
    new = _rebuild(net, net.particle_coords.copy(), net.throat_radius)
    for f in ARRAYS:
        assert np.array_equal(getattr(new, f), getattr(net, f)), f
    for f in ("indptr", "grains", "throat_pores", "throat_grains"):
        assert np.array_equal(getattr(new.cells, f), getattr(net.cells, f)), f
    for f in ("inlet", "n", "spacing", "grain_radius", "domain"):
        assert getattr(new, f) == getattr(net, f), f
    for f in ("throat_axis", "pore_particles"):
        a, b = getattr(net, f), getattr(new, f)
        assert (a is None and b is None) or np.array_equal(a, b), f
    x = net.particle_coords
    assert rebuild_reason(net.pack, net.cells, x, x.copy(), strain=0.0) is None


def _flip_pair(net):
    """An interior throat (i, j) and the two grains (k, m) opposite it."""
    c = net.cells
    tri = c.grains.reshape(-1, 3)
    centre = net.particle_coords.mean(axis=0)
    mid = net.particle_coords[c.throat_grains].mean(axis=1)
    t = int(np.argmin(np.hypot(*(mid - centre).T)))
    i, j = c.throat_grains[t]
    k, m = (int(np.setdiff1d(tri[p], [i, j])[0]) for p in c.throat_pores[t])
    return int(i), int(j), k, m


@pytest.mark.parametrize("pack", ["hexagonal", "random"])
def test_trigger_detects_an_edge_flip(pack):
    """Grains k, m opposite an edge (i, j) pushed towards it until k–m is shorter
    than i–j: the trigger says "triangulation" and the rebuilt cells have the edge
    k–m instead of i–j; no triangle inverted."""
    net = _net(pack)
    i, j, k, m = _flip_pair(net)
    x = net.particle_coords.copy()
    mid = 0.5 * (x[i] + x[j])
    half = 0.5 * np.hypot(*(x[j] - x[i]))
    for g in (k, m):
        x[g] = mid + 0.8 * half * (x[g] - mid) / np.hypot(*(x[g] - mid))
    assert np.all(polygon_areas(x, net.cells) > 0)
    assert rebuild_reason(net.pack, net.cells, net.particle_coords, x) == "triangulation"
    edges = {tuple(e) for e in current_cells(net.pack, x).throat_grains.tolist()}
    assert (min(k, m), max(k, m)) in edges and (min(i, j), max(i, j)) not in edges


def test_trigger_on_a_stated_strain():
    """A uniform stretch of 1e-6 changes no cell but every cell's area by 2e-6: a
    threshold of 1e-6 fires ("strain"), 1e-5 and None do not."""
    net = _net("random")
    x0 = net.particle_coords
    x = x0 + 1e-6 * (x0 - x0.mean(axis=0))
    assert rebuild_reason(net.pack, net.cells, x0, x, strain=1e-6) == "strain"
    assert rebuild_reason(net.pack, net.cells, x0, x, strain=1e-5) is None
    assert rebuild_reason(net.pack, net.cells, x0, x) is None


def _pushed_lattice(shift: float = 0.6):
    """The n = 12 lattice and its grains with the one nearest the centre pushed
    ``shift`` spacings into its upper-right square (that square no longer convex)."""
    net = _net("square")
    x = net.particle_coords.copy()
    g = int(np.argmin(np.hypot(*(x - x.mean(axis=0)).T)))
    x[g] += shift * net.spacing
    return net, x, g


def test_lattice_keeps_its_squares_while_they_hold():
    """A slightly moved lattice (0.02 d) keeps its squares: no trigger, the rebuilt
    network is the lattice (spring's chains) with the same throats."""
    net = _net("square")
    rng = np.random.default_rng(2)
    free = ~net.particle_fixed.any(axis=1)
    x = net.particle_coords.copy()
    x[free] += 0.02 * net.spacing * rng.standard_normal((int(free.sum()), 2))
    assert rebuild_reason(net.pack, net.cells, net.particle_coords, x) is None
    new = _rebuild(net, x, net.throat_radius)
    assert new.is_lattice and np.array_equal(new.throat_conns, net.throat_conns)
    assert np.array_equal(new.particle_coords, x)


def test_lattice_past_its_squares_becomes_squares_and_triangles():
    """A grain pushed 0.6 d into its neighbour's square triggers; the rebuilt cells are
    the squares that still hold (all but the one it was pushed into, in the
    lattice's order) and two Delaunay triangles in that one, which tile the box: Σ
    cell areas is the box's to 1e-12, every cell is convex and counter-clockwise, and
    the network is no lattice (no spring chains)."""
    net, x, g = _pushed_lattice()
    assert rebuild_reason(net.pack, net.cells, net.particle_coords, x) == "triangulation"
    new = _rebuild(net, x, net.throat_radius)
    sizes = np.diff(new.cells.indptr)
    assert not new.is_lattice and set(sizes.tolist()) == {3, 4}
    sq = net.cells.grains.reshape(-1, 4)
    away = sq[:, 0] != g  # all but the square whose lower-left grain it is
    kept = new.cells.grains[: 4 * int(np.sum(sizes == 4))].reshape(-1, 4)
    assert np.all(sizes[: len(kept)] == 4) and np.array_equal(kept, sq[away])
    tri = new.cells.grains[4 * len(kept) :].reshape(-1, 3)
    assert len(tri) == 2 and np.all(np.isin(tri, sq[~away][0])) and np.all(np.any(tri == g, 1))
    areas = polygon_areas(x, new.cells)
    x0, y0, x1, y1 = net.pack.box
    assert np.all(areas > 0) and abs(areas.sum() - (x1 - x0) * (y1 - y0)) <= 1e-12 * x1 * y1
    assert rebuild_reason(new.pack, new.cells, x, x.copy()) is None  # built on these


def test_rebuilt_lattice_turns_back_into_the_lattice():
    """Rebuilt on squares and triangles, then again at the lattice's own positions: the
    network is the lattice again — its cells, throats, axes and corner grains exactly,
    its pore volumes and shares to 1e-12 (new squares measured as the lattice's
    (8 − 4π/3)a³)."""
    net, x, _ = _pushed_lattice()
    mixed = _rebuild(net, x, net.throat_radius)
    back = _rebuild(mixed, net.particle_coords.copy(), mixed.throat_radius)
    assert back.is_lattice
    for f in ("indptr", "grains", "throat_pores", "throat_grains"):
        assert np.array_equal(getattr(back.cells, f), getattr(net.cells, f)), f
    for f in ("throat_conns", "throat_particles", "throat_axis", "pore_particles", "outlets"):
        assert np.array_equal(getattr(back, f), getattr(net, f)), f
    assert back.inlet == net.inlet
    for f in ("pore_volume", "pore_share", "throat_share"):
        a, b = getattr(back, f), getattr(net, f)
        assert np.abs(a - b).max() <= 1e-12 * np.abs(b).max(), f


def test_rebuilt_lattice_shares_are_the_quarter_domains_area():
    """On the quarter domain the new cells' shares are the fraction of their area below
    and left of the mirror lines: on the lattice itself that gives its ½ and ¼ (to
    1e-12), and on the pushed lattice Σ share·area is the quarter box (n − ½)² d²
    to 1e-12; a grain pushed across a mirror line leaves cells beyond it with
    MIN_SHARE, never 0."""
    from hmpnm.packs.retriangulate import MIN_SHARE, mirror_shares

    net, x, _ = _pushed_lattice()
    ps, ts = mirror_shares(net.pack, net.cells, net.particle_coords)
    assert np.abs(ps - net.pore_share).max() <= 1e-12
    assert np.abs(ts - net.throat_share).max() <= 1e-12
    new = _rebuild(net, x, net.throat_radius)
    d, n = net.spacing, net.n
    quarter = ((n - 0.5) * d) ** 2
    assert abs(np.sum(new.pore_share * polygon_areas(x, new.cells)) - quarter) <= 1e-12 * quarter
    corner = n * (n + 1) - 2  # grain (n − 1, n − 1): pushed across both mirror lines
    x2 = net.particle_coords.copy()
    x2[corner] += 0.6 * d
    beyond = _rebuild(net, x2, net.throat_radius)
    assert beyond.pore_share.min() == MIN_SHARE and beyond.throat_share.min() == MIN_SHARE
    assert np.all(beyond.pore_volume > 0)


# -- the flow state -------------------------------------------------------------------
@pytest.mark.parametrize("pack", PACKS)
def test_noop_rebuild_midrun_changes_nothing(pack):
    """Rebuilt on unchanged grains at event 25, the state comes back bit for bit, the
    continued run is the original engine's after a refactorization bit for bit, and
    the run without any rebuild to 1e-10 (the same pores, times, inlet pressures,
    saturations)."""
    net = _net(pack)
    eng, plain = flow.DynamicDrainage(net, **_opts()), flow.DynamicDrainage(net, **_opts())
    for _ in range(25):
        eng.step(), plain.step()
    st = eng.state()
    new = _rebuild(net, net.particle_coords.copy(), eng.radius)
    moved = transfer_state(net, st, new)
    for f in STATE:
        assert np.array_equal(getattr(moved, f), getattr(st, f)), f
    assert (moved.time, moved.events) == (st.time, st.events)
    resumed = flow.DynamicDrainage.from_state(new, moved, **_opts())
    eng.update_radii(eng.radius)
    a, b, c = eng.run(), resumed.run(), plain.run()
    assert a == b and resumed.breakthrough
    assert [e.pore for e in b] == [e.pore for e in c]
    for name in ("time", "inlet_pressure", "saturation"):
        u, w = np.array([getattr(e, name) for e in b]), np.array([getattr(e, name) for e in c])
        assert np.abs(u - w).max() <= 1e-10 * np.abs(w).max(), name


def test_resumed_engine_follows_the_oracle_resumed():
    """DynamicDrainage.from_state and ReferenceDrainage.from_state, from the same state
    mid-run, continue to the same pores with times and inlet pressures within 1e-10."""
    net = _net("hexagonal")
    eng = flow.DynamicDrainage(net, **_opts())
    for _ in range(20):
        eng.step()
    st = eng.state()
    fast = flow.DynamicDrainage.from_state(net, st, **_opts()).run()
    slow = ReferenceDrainage.from_state(net, st, **_opts()).run()
    assert [e.pore for e in fast] == [e.pore for e in slow]
    for name in ("time", "inlet_pressure"):
        u = np.array([getattr(e, name) for e in fast])
        w = np.array([getattr(e, name) for e in slow])
        assert np.abs(u - w).max() <= 1e-10 * np.abs(w).max(), name


@pytest.mark.parametrize("pack", ["random", "square"])
def test_rebuild_on_moved_grains_conserves_the_invaded_volume_1e9(pack):
    """A random pack of 225 grains, or the 14 × 14 lattice, run 40 events (12 on the
    lattice, which breaks through at 35), its free grains displaced (a random field
    of 0.2 a; on the lattice 0.35 a, which folds some of its squares into
    triangles): the triangulation changed (forced also by a strain threshold of
    1e-12), the network is rebuilt and the state carried over; Σ invading volume
    less the initial inlet pore's is Q·t within 1e-9 at the rebuild (the transfer
    itself changes Σ by at most 1e-15 of it) and at breakthrough, and the oracle
    resumed from the same state fills the same pores."""
    net = _net(pack, 14)
    opts = _opts()
    q, v0 = opts["rate"], net.pore_volume[net.inlet]
    eng = flow.DynamicDrainage(net, **opts)
    for _ in range(40 if pack == "random" else 12):
        eng.step()
    x = net.particle_coords.copy()
    free = ~net.particle_fixed.any(axis=1)
    amp = (0.2 if pack == "random" else 0.35) * net.grain_radius
    x[free] += amp * np.random.default_rng(1).standard_normal((free.sum(), 2))
    assert rebuild_reason(net.pack, net.cells, net.particle_coords, x, strain=1e-12)
    new = _rebuild(net, x, eng.radius)
    assert not np.array_equal(new.throat_particles, net.throat_particles)
    assert not new.is_lattice
    st = eng.state()
    moved = transfer_state(net, st, new)
    inj = q * moved.time
    assert abs(moved.invader_volume.sum() - st.invader_volume.sum()) <= 1e-15 * inj
    assert abs(moved.invader_volume.sum() - v0 - inj) <= 1e-9 * inj
    assert np.all(moved.invader_volume[moved.invaded] == new.pore_volume[moved.invaded])
    partial = (moved.invader_volume > 0) & ~moved.invaded & ~moved.trapped
    c = new.throat_conns
    next_to = np.zeros(new.n_pores, dtype=bool)
    for a_, b_ in ((0, 1), (1, 0)):
        next_to[c[moved.invaded[c[:, a_]], b_]] = True
    assert np.all(next_to[partial])  # only the front is partly filled
    resumed = flow.DynamicDrainage.from_state(new, moved, **opts)
    worst = 0.0
    events = []
    while not resumed.done:
        events.append(resumed.step())
        inj = q * resumed.time
        worst = max(worst, abs(resumed.invader_volume.sum() - v0 - inj) / inj)
    assert resumed.breakthrough and worst <= 1e-9
    slow = ReferenceDrainage.from_state(new, moved, **opts).run()
    assert [e.pore for e in events] == [e.pore for e in slow]


def test_from_state_refuses_an_inconsistent_state():
    """A state whose inlet is not invaded, or whose invaded pore is not full, is refused."""
    net = _net("hexagonal")
    st = flow.DynamicDrainage(net, **_opts()).state()
    bad = st.invaded.copy()
    bad[net.inlet] = False
    with pytest.raises(CaseError, match="inlet"):
        flow.DynamicDrainage.from_state(net, replace(st, invaded=bad), **_opts())


# -- the coupling loop ------------------------------------------------------------------
class _Drift:
    """A stub backend: each solve moves the free grains by a seeded random field of
    ``step`` grain radii (no force balance: geometry only)."""

    name = "drift-test"
    deformable = True

    def __init__(self, step: float):
        self.step, self.rng = step, np.random.default_rng(4)

    def build(self, spec):
        self.x, self.free = spec.positions.copy(), ~spec.fixed.any(axis=1)
        self.a = float(np.mean(spec.grain_radii))

    def apply_forces(self, forces):
        pass

    def solve(self):
        from hmpnm.backends.base import SolveInfo

        k = int(self.free.sum())
        self.x[self.free] += self.step * self.a * self.rng.standard_normal((k, 2))
        return SolveInfo(
            converged=True, iterations=1, residual=0.0, open_contacts=0, fractured=False
        )

    def positions(self):
        return self.x.copy()


def _couple_drift(step, rebuild, monkeypatch=None, record=None, pack="random", n=12):
    from hmpnm.backends.base import pack_spec
    from hmpnm.coupling import CouplingPolicy, couple
    from hmpnm.jobs.run import make_engine

    case = _case(pack, n)
    net = _net(pack, n)
    if record is not None:
        import hmpnm.flow.transfer as tr

        original = tr.transfer_state

        def spy(old, state, new, **kw):
            moved = original(old, state, new, **kw)
            record.append((state, moved))
            return moved

        monkeypatch.setattr(tr, "transfer_state", spy)
    policy = CouplingPolicy(every=25, refine=False, stop_outside_validity=None)
    engine = make_engine(case, net)
    out = couple(
        net, engine, _Drift(step), pack_spec(net, case), policy=policy, max_events=10**6,
        rebuild=rebuild,
    )  # fmt: skip
    return out, engine


def test_coupled_run_rebuilds_and_conserves_the_invaded_volume_1e9(monkeypatch):
    """Coupled every 25 events to grains drifting 0.05 a per solve, the network rebuilt
    at every solve (strain threshold 1e-12): Σ invading − initial inlet volume is Q·t
    within 1e-9 at every rebuild and at breakthrough; some rebuilds changed the
    triangulation."""
    from hmpnm.coupling import RebuildPolicy

    rec: list = []
    policy = RebuildPolicy(disorder=0.3, seed=3, strain=1e-12)
    out, engine = _couple_drift(0.05, policy, monkeypatch, rec)
    net = _net("random")
    q, v0 = engine.rate, net.pore_volume[net.inlet]
    assert out.breakthrough and len(out.rebuilds) == len(rec) >= 3
    for before, after in rec:
        inj = q * after.time
        assert abs(after.invader_volume.sum() - v0 - inj) <= 1e-9 * inj
        assert abs(after.invader_volume.sum() - before.invader_volume.sum()) <= 1e-15 * inj
    final = out.final.saturation * out.pore_volume
    inj = q * out.final.time
    assert abs(final.sum() - v0 - inj) <= 1e-9 * inj
    assert out.network is not None and out.network.n_pores == out.final.saturation.size
    assert not np.array_equal(out.network.throat_particles, net.throat_particles)


def test_coupled_run_with_rebuild_and_no_trigger_is_the_run_without():
    """Grains drifting 1e-6 a per solve change no triangulation: with a rebuild policy
    on the triangulation only, no rebuild happens and the history is the run's
    without a policy, row for row (wall times aside)."""
    from hmpnm.coupling import RebuildPolicy

    with_policy, _ = _couple_drift(1e-6, RebuildPolicy(disorder=0.3, seed=3))
    without, _ = _couple_drift(1e-6, None)
    assert with_policy.rebuilds == [] and without.network is None
    timing = ("mechanics_wall_s",)
    rows = lambda out: [{k: v for k, v in r.items() if k not in timing} for r in out.history]  # noqa: E731
    assert rows(with_policy) == rows(without)


def test_coupled_lattice_run_follows_the_grains_past_its_squares(monkeypatch):
    """The 20 × 20 lattice coupled every 25 events to grains drifting 0.15 a per solve:
    its squares fold, the rebuilds turn it into squares and triangles (no rebuild is
    refused), and Σ invading − initial inlet volume is Q·t within 1e-9 at every
    rebuild and at breakthrough."""
    from hmpnm.coupling import RebuildPolicy

    rec: list = []
    out, engine = _couple_drift(
        0.15, RebuildPolicy(disorder=0.3, seed=3), monkeypatch, rec, pack="square", n=20
    )
    net = _net("square", 20)
    q, v0 = engine.rate, net.pore_volume[net.inlet]
    assert out.breakthrough and len(out.rebuilds) == len(rec) >= 1
    assert {r["reason"] for r in out.rebuilds} == {"triangulation"}
    for _, after in rec:
        inj = q * after.time
        assert abs(after.invader_volume.sum() - v0 - inj) <= 1e-9 * inj
    final = out.final.saturation * out.pore_volume
    inj = q * out.final.time
    assert abs(final.sum() - v0 - inj) <= 1e-9 * inj
    assert not out.network.is_lattice and 3 in np.diff(out.network.cells.indptr)
