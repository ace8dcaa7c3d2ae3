"""The contract every mechanics backend keeps (run on each installed backend)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import scene

from hmpnm import physics
from hmpnm.backends import get

DEFORMABLE = [
    pytest.param("spring", id="spring"),
    pytest.param("contact", id="contact"),
    pytest.param("yade", id="yade", marks=pytest.mark.requires_yade),
    pytest.param("liggghts", id="liggghts", marks=pytest.mark.requires_liggghts),
]
ALL = [pytest.param("rigid", id="rigid"), *DEFORMABLE]

#: how closely each backend keeps symmetry and equilibrium (DEM relaxes to a tolerance;
#: contact to 1e-6·F0, and its friction history makes the second load path-dependent)
RTOL = {"spring": 1e-9, "contact": 1e-4, "yade": 0.03, "liggghts": 0.03}


@pytest.mark.parametrize("name", ALL)
def test_build_returns_initial_positions_in_order(name):
    net, spec = scene(6)
    with get(name)() as be:
        be.build(spec)
        x = be.positions()
    assert x.shape == (net.n_particles, 2)
    assert np.allclose(x, spec.positions, rtol=0, atol=1e-9 * spec.radius)


@pytest.mark.parametrize("name", ALL)
def test_uniform_pressure_moves_nothing(name):
    net, spec = scene(6)
    f = physics.pore_forces(
        np.full(net.n_pores, 1e3), net.pore_particles, spec.radius, net.n_particles
    )
    with get(name)() as be:
        be.build(spec)
        be.apply_forces(f)
        info = be.solve()
        x = be.positions()
    assert info.converged
    assert np.abs(x - spec.positions).max() <= 1e-3 * spec.initial_overlap + 1e-15


@pytest.mark.parametrize("name", DEFORMABLE)
def test_point_load_moves_the_grain_its_way_and_symmetrically(name):
    """A load on grain (I, J) along −x and the mirrored load on (J, I) along −y give
    mirrored displacement fields; the loaded grain moves with its load."""
    net, spec = scene(6)
    m = net.n + 1
    load = 0.05 * spec.confining_force
    gi, gj = 4, 2
    a_idx, b_idx = gj * m + gi, gi * m + gj
    fa = np.zeros((net.n_particles, 2))
    fa[a_idx, 0] = -load
    fb = np.zeros((net.n_particles, 2))
    fb[b_idx, 1] = -load
    with get(name)() as be:
        be.build(spec)
        be.apply_forces(fa)
        be.solve()
        ua = be.positions() - spec.positions
        be.apply_forces(fb)
        be.solve()
        ub = be.positions() - spec.positions
    assert ua[a_idx, 0] < 0
    assert ub[b_idx, 1] < 0
    # mirror about the diagonal: grain (I, J) ↔ (J, I), x ↔ y
    ua_grid = ua.reshape(m, m, 2)
    ub_grid = ub.reshape(m, m, 2)
    mirrored = np.transpose(ub_grid, (1, 0, 2))[..., ::-1]
    scale = np.abs(ua).max()
    assert np.abs(ua_grid - mirrored).max() <= RTOL[name] * scale + 1e-18


def _alive(pid: int) -> bool:
    import psutil

    try:
        return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


@pytest.mark.parametrize("name", ALL)
def test_close_is_idempotent_and_context_manager_closes(name):
    """Leaving the context frees the engine: a DEM backend's worker process is gone
    (and LIGGGHTS' scratch folder); a second close() is harmless."""
    from pathlib import Path

    _net, spec = scene(6)
    be = get(name)()
    with be:
        be.build(spec)
        pid = getattr(be, "worker_pid", None)
        workdir = getattr(getattr(be, "worker", None), "workdir", None)
    if name in ("yade", "liggghts"):
        assert pid is not None
        assert be.worker_pid is None
        assert not _alive(pid)
    else:
        assert pid is None  # in-process: nothing to free
    if workdir is not None:
        assert not Path(workdir).exists()
    be.close()  # a second close does no harm
    if pid is not None:
        assert not _alive(pid)
