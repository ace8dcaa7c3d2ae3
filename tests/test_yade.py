"""The YADE backend: agreement with spring, rearrangement, robustness, no sockets."""

from __future__ import annotations

import os
import re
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
    DEM and the spring model's Hertz chains agree: max |u| within 5 %, RMSD of the difference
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


def test_a_yade_run_leaves_no_tmp_yade_folder():
    # libyade makes an empty /tmp/yade-XXXXXX when the worker imports it; the worker
    # names it in its hello and removes it (other processes' such folders may come and
    # go meanwhile, so the test follows this worker's own folder)
    net, spec = scene(8)
    with get("yade")() as be:
        be.build(spec)
        made = be.worker.ready.get("yade_tmp_dir")
        be.apply_forces(inlet_load(net, spec, 0.1))
        be.solve()
        assert made is not None and re.fullmatch(r"/tmp/yade-\w{6}", made), made
        assert not os.path.lexists(made)
    assert not os.path.lexists(made)


def test_killed_worker_is_a_clear_backend_error_within_the_timeout():
    net, spec = scene(
        30, **{"dem.max_steps": 10**9, "dem.unbalanced_tol": 1e-12, "dem.timeout_s": 60.0}
    )
    with get("yade")() as be:
        be.build(spec)
        be.apply_forces(inlet_load(net, spec, 0.1))
        pid = be.worker_pid
        threading.Timer(0.5, lambda: os.kill(pid, signal.SIGKILL)).start()
        # the death is seen as such, not waited out to the 60 s solve timeout
        with pytest.raises(BackendError, match=r"worker died|worker exited"):
            be.solve()


def test_hung_worker_times_out():
    net, spec = scene(
        30, **{"dem.max_steps": 10**9, "dem.unbalanced_tol": 1e-12, "dem.timeout_s": 2.0}
    )
    with get("yade")() as be:
        be.build(spec)
        be.apply_forces(inlet_load(net, spec, 0.1))
        # 10⁹ steps at a tolerance of 1e-12 never end: only the 2 s timeout stops it
        with pytest.raises(BackendError, match="timeout"):
            be.solve()


# --- avoid_granular_ratcheting: Ig2_Sphere_Sphere_ScGeom's shear-increment law ---

GOLDEN = os.path.join(os.path.dirname(__file__), "golden")
IG2_NAME = "Ig2_Sphere_Sphere_ScGeom"
IG2_DEFAULT = f"        [{IG2_NAME}()],\n"


def _golden(name):
    with open(os.path.join(GOLDEN, name)) as fh:
        return fh.read()


def test_avoid_granular_ratcheting_reaches_worker_and_standalone_scenes():
    """Unset, the scene is the golden one (YADE's default, True); set, the flag is
    written typed into Ig2_Sphere_Sphere_ScGeom of both scenes, with a comment line,
    and nothing else changes; a non-bool is refused before anything is rendered."""
    from test_templates import STANDALONE, _spec

    from hmpnm.backends import options_for
    from hmpnm.backends.dem import templates
    from hmpnm.backends.dem.yade import YadeBackend

    spec = _spec()
    for mode, extra in (("worker", {"case_id": "S17"}), ("standalone", STANDALONE)):
        gold = _golden(f"yade_scene_S17_n2_{mode}.py.golden")
        assert IG2_DEFAULT in gold
        assert templates.render_yade(spec, mode, **extra) == gold
        assert templates.render_yade(spec, mode, avoid_granular_ratcheting=None, **extra) == gold
        for flag in (False, True):
            text = templates.render_yade(spec, mode, avoid_granular_ratcheting=flag, **extra)
            line = f"        [Ig2_Sphere_Sphere_ScGeom(avoidGranularRatcheting={flag})],\n"
            note = f"# Shear increment: {IG2_NAME}.avoidGranularRatcheting = {flag}.\n"
            assert text.count(line) == 1 and text.count(note) == 1
            assert text.replace(line, IG2_DEFAULT).replace(note, "") == gold
            compile(text, "scene.py", "exec")
    files = YadeBackend.standalone_files(
        spec, case_id="S17", forces=np.zeros((9, 2)), forces_note="zero", steps=10,
        avoid_granular_ratcheting=False,
    )  # fmt: skip
    script = next(f.text for f in files if f.role == "script")
    assert "Ig2_Sphere_Sphere_ScGeom(avoidGranularRatcheting=False)" in script
    plain = YadeBackend.standalone_files(
        spec, case_id="S17", forces=np.zeros((9, 2)), forces_note="zero", steps=10
    )
    assert IG2_DEFAULT in next(f.text for f in plain if f.role == "script")
    # routed to yade only; typed
    mixed = {"avoid_granular_ratcheting": False, "factorization": "superlu"}
    assert options_for(YadeBackend, mixed) == {"avoid_granular_ratcheting": False}
    for bad in ("false", 0, 1.0):
        with pytest.raises(BackendError, match="avoid_granular_ratcheting"):
            YadeBackend(avoid_granular_ratcheting=bad)
        with pytest.raises(BackendError, match="avoid_granular_ratcheting"):
            templates.render_yade(spec, "worker", case_id="S17", avoid_granular_ratcheting=bad)


def test_avoid_granular_ratcheting_is_what_the_engine_holds_and_is_reported():
    """The worker reads the flag back from the built scene's functor; solver_settings
    (summary.json's ``solver``) reports it, YADE's True when the option is unset."""
    _net, spec = scene(4)
    for opts, held in (({}, True), ({"avoid_granular_ratcheting": False}, False)):
        with get("yade")(**opts) as be:
            be.build(spec)
            assert be.build_info["avoid_granular_ratcheting"] == [held]
            assert be.solver_settings() == {"yade_avoid_granular_ratcheting": held}


TWO_SPHERES = r"""
import json, sys, types
sys.path.insert(0, sys.argv[1])
sys.modules.setdefault("IPython", types.SimpleNamespace(__version__="8.5.0"))
from yade import O, utils
from yade.minieigenHP import Vector3
from yade.wrapper import (Bo1_Sphere_Aabb, ForceResetter, FrictMat, Ig2_Sphere_Sphere_ScGeom,
    InsertionSortCollider, InteractionLoop, Ip2_FrictMat_FrictMat_MindlinPhys,
    Law2_ScGeom_MindlinPhys_Mindlin, NewtonIntegrator)
a, d, dt = float(sys.argv[2]), float(sys.argv[3]), 1e-7
res = {}
for flag in (True, False):
    O.reset()
    mat = O.materials.append(FrictMat(young=1e6, poisson=0.3, density=2650, frictionAngle=0.46))
    b1 = utils.sphere((0, 0, 0), a, material=mat)
    b2 = utils.sphere((2 * a - d, 0, 0), a, material=mat)
    for b in (b1, b2):
        b.state.blockedDOFs = "xyzXYZ"
        O.bodies.append(b)
    O.engines = [ForceResetter(), InsertionSortCollider([Bo1_Sphere_Aabb()]),
        InteractionLoop([Ig2_Sphere_Sphere_ScGeom(avoidGranularRatcheting=flag)],
            [Ip2_FrictMat_FrictMat_MindlinPhys()], [Law2_ScGeom_MindlinPhys_Mindlin()]),
        NewtonIntegrator(damping=0.0)]
    O.dt = dt
    O.step()  # the contact exists, no shear yet
    b2.state.vel = Vector3(0, 0.01, 0)  # normal along x: a tangential velocity
    b1.state.angVel = Vector3(0, 0, 3.0)
    b2.state.angVel = Vector3(0, 0, 5.0)
    O.step()
    i = O.interactions[0, 1]
    res[str(flag)] = [float(i.geom.shearInc[1]), float(i.phys.shearForce[1])]
print(json.dumps(res))
"""


def test_the_flag_is_a_tangential_stiffness_factor_alpha_on_equal_spheres():
    """What avoidGranularRatcheting does to the shear increment (YADE's
    ScGeom::getIncidentVel, which Law2_ScGeom_MindlinPhys_Mindlin takes through
    ScGeom::shearIncrement()): True gives α(Δu_j − Δu_i)·t − a(Δθ_i + Δθ_j) with
    α = 2a/(2a − δ); False the contact points' relative displacement,
    (Δu_j − Δu_i)·t − (a − δ/2)(Δθ_i + Δθ_j), as LIGGGHTS' default surface model
    (lever arm radius − δ/2).  On equal spheres the first is α × the second: the
    flag scales the tangential stiffness by α (1.040 at S17's h0/a = 0.077)."""
    import json
    import subprocess

    from hmpnm.backends.dem.yade import yade_py_dir, yade_python

    a, d, dt = 1e-3, 7.663e-5, 1e-7
    res = subprocess.run(
        [yade_python(), "-c", TWO_SPHERES, yade_py_dir(), repr(a), repr(d)],
        capture_output=True, text=True, timeout=120,
        env=dict(os.environ, OMP_NUM_THREADS="1", HOME=os.environ.get("HOME", "/tmp")),
    )  # fmt: skip
    assert res.returncode == 0, res.stderr[-2000:]
    got = json.loads(res.stdout.strip().splitlines()[-1])
    alpha = 2 * a / (2 * a - d)
    du, dth = 0.01 * dt, (3.0 + 5.0) * dt
    assert got["True"][0] == pytest.approx(alpha * du - a * dth, rel=1e-9)
    assert got["False"][0] == pytest.approx(du - (a - d / 2) * dth, rel=1e-9)
    assert got["True"][0] / got["False"][0] == pytest.approx(alpha, rel=1e-9)
    assert got["True"][1] / got["False"][1] == pytest.approx(alpha, rel=1e-9)  # shear force


def _max_u(case, runs):
    """max |u| (m) and summary.json's ``solver`` of one run per (backend, options)."""
    import hmpnm

    m, solver = {}, {}
    for key, (backend, opts) in runs.items():
        r = hmpnm.run(case, backend=backend, backend_options=opts)
        m[key], solver[key] = r.summary["max_displacement_m"], r.summary["solver"]
    print(case.case_id, {k: f"{v * 1e3:.5f} mm" for k, v in m.items()})
    return m, solver


@pytest.mark.slow
@pytest.mark.requires_liggghts
def test_s17_n20_flag_off_and_on_against_liggghts_and_contact():
    """S17, n = 20, DEM relaxed to 1e-5, coupled every 25 events.  Measured (max |u|
    mm): contact 0.13257, LIGGGHTS 0.13251, YADE on (default) 0.13268 (+0.12 % vs
    LIGGGHTS), YADE off 0.13318 (+0.50 %).  Off is the softer law (its tangential
    stiffness is 1/α = 1/1.040 of on's), by 0.38 %; it does not bring YADE closer
    to LIGGGHTS on S17, where the two already agree.  Asserted with about twice the
    measured margins: off within 1 % of LIGGGHTS, off 0.1–1 % softer than on."""
    from hmpnm.case import paper

    case = paper("S17").replace(**{"network.n": 20, "dem.unbalanced_tol": 1e-5})
    runs = {
        "contact": ("contact", None),
        "liggghts": ("liggghts", None),
        "on": ("yade", None),
        "off": ("yade", {"avoid_granular_ratcheting": False}),
    }
    m, solver = _max_u(case, runs)
    assert solver["on"]["yade_avoid_granular_ratcheting"] is True
    assert solver["off"]["yade_avoid_granular_ratcheting"] is False
    assert abs(m["off"] / m["liggghts"] - 1) < 0.01, m
    assert 0.001 < m["off"] / m["on"] - 1 < 0.01, m
    assert abs(m["contact"] / m["liggghts"] - 1) < 0.005, m


@pytest.mark.slow
@pytest.mark.requires_liggghts
def test_s3_n20_flag_off_closes_the_gap_to_liggghts():
    """S3 (σ' 25 kPa: h0/a = 0.36, α = 1.216), n = 20, DEM relaxed to 1e-5, every
    25 events, where YADE's default was the outlier.  Measured (max |u| mm):
    contact 0.052474, LIGGGHTS 0.052464, YADE on 0.051008 (−2.78 % vs LIGGGHTS),
    YADE off 0.052454 (−0.02 %).  Asserted: off within 0.5 % of LIGGGHTS (25× the
    measured gap; going from tolerance 1e-3 to 1e-5 moved YADE's S3 value by 0.6 %,
    so a tighter bound would test the relaxation, not the law), on more than 2 %
    below."""
    from hmpnm.case import paper

    case = paper("S3").replace(**{"network.n": 20, "dem.unbalanced_tol": 1e-5})
    runs = {
        "liggghts": ("liggghts", None),
        "on": ("yade", None),
        "off": ("yade", {"avoid_granular_ratcheting": False}),
    }
    m, solver = _max_u(case, runs)
    assert solver["off"]["yade_avoid_granular_ratcheting"] is False
    assert abs(m["off"] / m["liggghts"] - 1) < 0.005, m
    assert m["on"] / m["liggghts"] - 1 < -0.02, m
