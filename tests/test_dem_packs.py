"""YADE and LIGGGHTS on packs beyond the square lattice (MODEL.md §12): per-grain
positions, radii and masses reach the engines, a pack in equilibrium stays put, and
a coupled run on a hexagonal pack completes."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import scene_of

from hmpnm.backends import get
from hmpnm.backends.base import PackSpec, overlapping_pairs
from hmpnm.backends.dem.templates import grain_masses
from hmpnm.case import paper

ENGINES = [
    pytest.param("yade", marks=pytest.mark.requires_yade),
    pytest.param("liggghts", marks=pytest.mark.requires_liggghts),
]
#: DEM steps every zero-load settle runs at least (the packs start in equilibrium,
#: so without them the relaxation would stop before its first step).
SETTLE_STEPS = 20_000


def hexagonal_case(n: int, **changes):
    return paper("S17").replace(**{"network.pack": "hexagonal", "network.n": n, **changes})


def hertz_relaxed(spec: PackSpec, radii: np.ndarray) -> np.ndarray:
    """Grain centres of ``spec`` with ``radii`` in frictionless Hertz equilibrium
    (held DOFs kept): the minimum of Σ (8/15) E* √R_ij h_ij^(5/2)."""
    from scipy.optimize import minimize, root
    from scipy.spatial import cKDTree

    x0, a = spec.positions, spec.radius
    pairs = cKDTree(x0).query_pairs(2.2 * radii.max(), output_type="ndarray")
    i, j = pairs[:, 0], pairs[:, 1]
    c = 4.0 / 3.0 * spec.effective_modulus * np.sqrt(radii[i] * radii[j] / (radii[i] + radii[j]))
    free = ~spec.fixed.ravel()
    scale = spec.confining_force * a  # energy unit; lengths in radii

    def energy(q):
        x = x0.ravel().copy()
        x[free] += q * a
        x = x.reshape(-1, 2)
        d = x[j] - x[i]
        dist = np.hypot(*d.T)
        h = np.maximum(radii[i] + radii[j] - dist, 0.0)
        f = c * h**1.5
        g = np.zeros_like(x)
        fn = (f / dist)[:, None] * d  # dU/dx_i = f·n_ij, dU/dx_j = −f·n_ij
        np.add.at(g, i, fn)
        np.add.at(g, j, -fn)
        return float(np.sum(0.4 * c * h**2.5)) / scale, g.ravel()[free] * a / scale

    start = minimize(energy, np.zeros(int(free.sum())), jac=True, method="L-BFGS-B").x
    # L-BFGS stops on the energy's round-off; a root of the force finishes the job
    res = root(lambda q: energy(q)[1], start, method="hybr", options={"xtol": 1e-14})
    assert np.abs(energy(res.x)[1]).max() < 1e-9, res.message  # force below 1e-9·F0
    x = x0.ravel().copy()
    x[free] += res.x * a
    return x.reshape(-1, 2)


def polydisperse_spec(n: int = 6, spread: float = 0.03, seed: int = 3) -> PackSpec:
    """A hexagonal pack with radii perturbed uniformly by ±``spread`` and its grains
    moved to frictionless Hertz equilibrium."""
    _, spec = scene_of(hexagonal_case(n))
    rng = np.random.default_rng(seed)
    radii = spec.radius * (1.0 + spread * rng.uniform(-1.0, 1.0, spec.n_particles))
    x = hertz_relaxed(spec, radii)
    contacts = overlapping_pairs(x, radii)
    i, j = contacts[:, 0], contacts[:, 1]
    overlap = radii[i] + radii[j] - np.hypot(*(x[j] - x[i]).T)
    return dataclasses.replace(
        spec,
        positions=x,
        radii=radii,
        radius=float(radii.mean()),
        contacts=contacts,
        initial_overlap=float(overlap.mean()),
    )


def settle_spec(pack: str) -> PackSpec:
    if pack == "hexagonal n=8":
        spec = scene_of(hexagonal_case(8))[1]
    elif pack == "random n=19":
        case = paper("S17").replace(**{"network.pack": "random", "network.n": 19})
        spec = scene_of(case)[1]
    else:
        spec = polydisperse_spec()
    return dataclasses.replace(spec, dem=dataclasses.replace(spec.dem, settle_steps=SETTLE_STEPS))


def test_polydisperse_pack_is_polydisperse_and_in_contact():
    """The helper pack really has unequal radii, every grain in contact, and moved
    off the hexagonal lattice (else the settle test below tests nothing new)."""
    spec = polydisperse_spec()
    hexa = scene_of(hexagonal_case(6))[1]
    r = spec.grain_radii
    assert r.max() / r.min() > 1.04
    assert np.all(np.bincount(spec.contacts.ravel(), minlength=spec.n_particles) >= 2)
    assert np.abs(spec.positions - hexa.positions).max() > 0.01 * r.min()


@pytest.mark.parametrize("pack", ["hexagonal n=8", "polydisperse", "random n=19"])
@pytest.mark.parametrize("engine", ENGINES)
def test_pack_in_equilibrium_settles_in_place_under_zero_load(engine, pack):
    """Built from the pack's positions and radii and relaxed for 20 000 steps with no
    fluid force, no grain moves by 1 % of the smallest radius and no contact opens
    or closes; the engine holds the pack's radii (and, LIGGGHTS, its masses)."""
    spec = settle_spec(pack)
    r_min = float(spec.grain_radii.min())
    with get(engine)() as be:
        be.build(spec)
        np.testing.assert_allclose(be.build_info["radii"], spec.grain_radii, rtol=1e-12)
        if engine == "liggghts":
            np.testing.assert_allclose(be.build_info["masses"], grain_masses(spec), rtol=1e-12)
        assert np.abs(be.positions() - spec.positions).max() < 1e-9 * r_min
        be.apply_forces(np.zeros_like(spec.positions))
        info = be.solve()
        moved = float(np.hypot(*(be.positions() - spec.positions).T).max())
    print(f"{engine} {pack}: max move {moved / r_min:.3g} r_min in {info.iterations} steps")
    assert info.converged and info.iterations >= SETTLE_STEPS
    assert moved < 0.01 * r_min, moved / r_min
    assert info.details["contacts_lost"] == 0 and info.details["contacts_gained"] == 0
    assert not info.rearranged


@pytest.mark.parametrize("engine", ENGINES)
def test_perturbed_radii_at_hexagonal_positions_move_grains_past_the_settle_bound(engine):
    """The control of the settle test: the same radii at the unrelaxed hexagonal
    positions are out of balance, and the engine moves a grain by more than 1 % of
    the smallest radius (measured: 2.0 % on both engines)."""
    spec = settle_spec("polydisperse")
    hexa = scene_of(hexagonal_case(6))[1]
    start = dataclasses.replace(
        spec, positions=hexa.positions, contacts=overlapping_pairs(hexa.positions, spec.radii)
    )
    with get(engine)() as be:
        be.build(start)
        be.apply_forces(np.zeros_like(start.positions))
        assert be.solve().converged
        moved = float(np.hypot(*(be.positions() - start.positions).T).max())
    assert moved > 0.01 * float(spec.grain_radii.min())


def corner_push(spec: PackSpec, fraction: float = 0.5) -> np.ndarray:
    """Forces (N) pushing the free grains away from the corner, largest
    ``fraction``·F0, decaying over four mean radii."""
    x = spec.positions
    d = np.hypot(*x.T)
    f = fraction * spec.confining_force * np.exp(-d / (4 * spec.radius))
    return np.column_stack([f, f]) * ~spec.fixed


def _worker_displacement(engine: str, spec: PackSpec, forces: np.ndarray) -> np.ndarray:
    with get(engine)() as be:
        be.build(spec)
        be.apply_forces(forces)
        be.solve()
        return be.positions() - spec.positions


@pytest.mark.requires_yade
def test_standalone_yade_scene_of_a_polydisperse_pack_matches_the_worker(tmp_path):
    """The standalone scene (per-grain rows, its own free-DOF ratio) relaxes the pack
    under a load to the worker's displacements, within 2 % of max |u|."""
    import os
    import subprocess

    from hmpnm.backends.dem.yade import YadeBackend

    spec = polydisperse_spec()
    forces = corner_push(spec)
    for f in YadeBackend.standalone_files(
        spec, case_id="poly", forces=forces, forces_note="corner push", steps=0
    ):
        (tmp_path / f.name).write_text(f.text)
    res = subprocess.run(
        ["/usr/bin/python3", str(tmp_path / "scene.py")],
        capture_output=True,
        text=True,
        timeout=300,
        env=dict(os.environ, HOME=str(tmp_path)),
    )
    assert res.returncode == 0, res.stderr[-2000:]
    u_alone = np.loadtxt(tmp_path / "positions.csv") - spec.positions
    u_worker = _worker_displacement("yade", spec, forces)
    scale = np.hypot(*u_worker.T).max()
    print(f"yade standalone vs worker: {np.abs(u_alone - u_worker).max() / scale:.3g} max|u|")
    assert scale > 0.01 * spec.grain_radii.min()
    assert np.abs(u_alone - u_worker).max() < 0.02 * scale


@pytest.mark.requires_liggghts
def test_standalone_liggghts_deck_of_a_polydisperse_pack_matches_the_worker(tmp_path):
    """The standalone deck (pack.data with per-grain diameters, one mass per atom)
    run for 40 000 steps reaches the worker's displacements within 2 % of max |u|."""
    import os
    import subprocess

    from hmpnm.backends.dem.liggghts import MPI_ENV, LiggghtsBackend

    exe = "/usr/bin/liggghts"
    if not os.path.exists(exe):
        pytest.skip("no liggghts executable")
    spec = polydisperse_spec()
    forces = corner_push(spec)
    files = LiggghtsBackend.standalone_files(
        spec, case_id="poly", forces=forces, forces_note="corner push", steps=40_000
    )
    assert "pack.data" in [f.name for f in files]
    for f in files:
        (tmp_path / f.name).write_text(f.text)
    res = subprocess.run(
        [exe, "-in", "deck.in", "-log", "none", "-screen", "none"],
        cwd=tmp_path,
        env=dict(os.environ, **MPI_ENV),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    rows = (tmp_path / "positions.dump").read_text().splitlines()
    data = np.array([r.split() for r in rows[rows.index("ITEM: ATOMS id x y ") + 1 :]], float)
    u_alone = data[np.argsort(data[:, 0]), 1:] - spec.positions
    u_worker = _worker_displacement("liggghts", spec, forces)
    scale = np.hypot(*u_worker.T).max()
    print(f"liggghts standalone vs worker: {np.abs(u_alone - u_worker).max() / scale:.3g} max|u|")
    assert scale > 0.01 * spec.grain_radii.min()
    assert np.abs(u_alone - u_worker).max() < 0.02 * scale


@pytest.fixture(scope="module")
def contact_run():
    import hmpnm

    return hmpnm.run(hexagonal_case(8), backend="contact")


@pytest.mark.parametrize("engine", ENGINES)
def test_coupled_run_on_hexagonal_n8_completes_and_agrees_with_contact(engine, contact_run):
    """Under S17's fluid forces the coupled run on the hexagonal n = 8 pack reaches
    breakthrough on the engine with the same events as "contact", valid, not
    rearranged, and its final max |u| within 2 % of contact's (measured: YADE
    −0.8 %, LIGGGHTS −0.01 %)."""
    import hmpnm

    ref = contact_run.summary
    s = hmpnm.run(hexagonal_case(8), backend=engine).summary
    u, u_ref = s["max_displacement_m"], ref["max_displacement_m"]
    print(f"{engine}: max|u| {u * 1e3:.6g} mm, contact {u_ref * 1e3:.6g} mm")
    assert s["breakthrough"] and s["valid"] and not s["rearranged"]
    assert s["events"] == ref["events"]
    assert u_ref > 0.01 * hexagonal_case(8).grains.radius_m  # the forces deform the pack
    assert abs(u / u_ref - 1) < 0.02
