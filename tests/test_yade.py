"""The YADE backend: agreement with spring, rearrangement, robustness, no sockets."""

from __future__ import annotations

import os
import signal
import threading
import time

import numpy as np
import pytest
from conftest import inlet_load, relaxed, scene

from hmpnm.backends import get
from hmpnm.errors import BackendError

pytestmark = pytest.mark.requires_yade


def test_frictionless_n8_small_load_agrees_with_spring_within_5pct():
    """Where the frictionless lattice is stable and the pre-load's geometric stiffness
    (F0/spacing against the axial K0) is negligible — E* = 50 MPa, h0/a = 3.6e-3 —
    DEM and the exact Hertz chains agree: max |u| within 5 %, RMSD of the difference
    below 5 % of max |u| (measured: 0.6 % and 0.4 %)."""
    net, spec = scene(8, **{"grains.friction_coefficient": 0.0, "grains.effective_modulus_Pa": 5e7})
    r = relaxed(("spring", "yade"), spec, inlet_load(net, spec, 0.05))
    us, uy = r["spring"][0], r["yade"][0]
    m_s, m_y = np.hypot(*us.T).max(), np.hypot(*uy.T).max()
    rmsd = np.sqrt(np.mean(np.sum((uy - us) ** 2, axis=1)))
    assert abs(m_y / m_s - 1) < 0.05, (m_s, m_y)
    assert rmsd / m_s < 0.05, rmsd / m_s
    assert not r["yade"][1].rearranged and not r["yade"][1].fractured


def test_frictionless_n8_default_modulus_differs_by_geometric_stiffness():
    """At E* = 500 kPa (h0/a = 0.077) the DEM pack is softer than the chains: the
    pre-compressed contacts tilt and F0 turns with them, a transverse stiffness
    −F0/s the axial model leaves out.  The difference is real and bounded."""
    net, spec = scene(8, **{"grains.friction_coefficient": 0.0})
    r = relaxed(("spring", "yade"), spec, inlet_load(net, spec, 0.05))
    m_s = np.hypot(*r["spring"][0].T).max()
    m_y = np.hypot(*r["yade"][0].T).max()
    assert 1.02 < m_y / m_s < 1.5, (m_s, m_y)


def test_frictional_n20_moderate_load_reports_both():
    """With friction the DEM pack is stiffer than the chains: Mindlin tangential
    stiffness couples neighbouring rows and columns, which the axial block-spring
    model leaves uncoupled (measured: yade's max |u| about half of spring's)."""
    net, spec = scene(20)
    r = relaxed(("spring", "yade"), spec, inlet_load(net, spec, 0.1))
    us, uy = r["spring"][0], r["yade"][0]
    m_s, m_y = np.hypot(*us.T).max(), np.hypot(*uy.T).max()
    rmsd = np.sqrt(np.mean(np.sum((uy - us) ** 2, axis=1)))
    print(f"n=20 mu=0.5: max|u| spring {m_s:.4g} m, yade {m_y:.4g} m, rmsd/max {rmsd / m_s:.3f}")
    assert np.isfinite(m_y) and m_y > 0
    assert not r["yade"][1].rearranged
    assert 0.25 < m_y / m_s < 1.0


@pytest.mark.parametrize(("friction", "expect"), [(0.0, True), (0.5, False)])
def test_frictionless_n12_rearranges_without_load_frictional_does_not(friction, expect):
    """MODEL.md §7: a pre-compressed frictionless square lattice above n ≈ 10 buckles
    into a denser packing with no load at all; friction 0.5 holds it.  A 1e-4·a
    imperfection and 30 000 settling steps give the instability room to show."""
    net, spec = scene(
        12,
        **{"grains.friction_coefficient": friction, "dem.jitter": 1e-4, "dem.settle_steps": 30000},
    )
    with get("yade")() as be:
        be.build(spec)
        be.apply_forces(np.zeros((net.n_particles, 2)))
        info = be.solve()
    assert info.rearranged is expect
    if expect:
        assert info.details["contacts_gained"] > 0


def test_cli_compare_s17_spring_yade_n20(cli, tmp_path):
    out = tmp_path / "cmp"
    res = cli(
        "compare", "S17", "--backends", "spring,yade", "--n", "20", "--out", str(out), "--quiet"
    )
    assert res.returncode == 0, res.stderr
    import pandas as pd
    from conftest import assert_png_not_blank

    t = pd.read_csv(out / "compare.csv", index_col=0)
    assert list(t.index) == ["spring", "yade"]
    assert t.loc["yade", "max_displacement_m"] > 0
    assert t.loc["spring", "rmsd_vs_spring_m"] == 0
    assert (t["coupling_every"] == t["coupling_every"].iloc[0]).all()
    assert_png_not_blank(out / "compare.png", min_w=500, min_h=200)


def _listening(pids):
    import psutil

    found = []
    for pid in pids:
        try:
            proc = psutil.Process(pid)
            conns = proc.net_connections(kind="inet")
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue
        for c in conns:
            if c.status == psutil.CONN_LISTEN or (c.type == 2 and not c.raddr):  # UDP bound
                found.append((pid, c))
    return found


def test_no_listening_socket_during_a_yade_run():
    psutil = pytest.importorskip("psutil")
    net, spec = scene(12)
    me = os.getpid()
    seen = []
    stop = threading.Event()

    def watch():
        while not stop.is_set():
            tree = [me] + [c.pid for c in psutil.Process(me).children(recursive=True)]
            seen.extend(_listening(tree))
            time.sleep(0.02)

    before = _listening([me])
    t = threading.Thread(target=watch)
    t.start()
    try:
        with get("yade")() as be:
            be.build(spec)
            assert be.worker_pid in [c.pid for c in psutil.Process(me).children(recursive=True)]
            be.apply_forces(inlet_load(net, spec, 0.1))
            be.solve()
    finally:
        stop.set()
        t.join()
    assert before == [] and seen == [], seen


def test_killed_worker_is_a_clear_backend_error_within_the_timeout():
    net, spec = scene(
        30, **{"dem.max_steps": 10**9, "dem.unbalanced_tol": 1e-12, "dem.timeout_s": 60.0}
    )
    with get("yade")() as be:
        be.build(spec)
        be.apply_forces(inlet_load(net, spec, 0.1))
        pid = be.worker_pid
        threading.Timer(0.5, lambda: os.kill(pid, signal.SIGKILL)).start()
        t0 = time.time()
        with pytest.raises(BackendError, match=r"worker died|worker exited"):
            be.solve()
        assert time.time() - t0 < 30


def test_hung_worker_times_out():
    net, spec = scene(
        30, **{"dem.max_steps": 10**9, "dem.unbalanced_tol": 1e-12, "dem.timeout_s": 2.0}
    )
    with get("yade")() as be:
        be.build(spec)
        be.apply_forces(inlet_load(net, spec, 0.1))
        t0 = time.time()
        with pytest.raises(BackendError, match="timeout"):
            be.solve()
        assert time.time() - t0 < 10
