"""Shared fixtures and the engine-availability markers."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def scene_of(case):
    """(network, pack spec) of a case."""
    from hmpnm import network
    from hmpnm.backends.base import pack_spec

    net = network.from_case(case)
    return net, pack_spec(net, case)


def scene(n: int, **changes):
    """(network, pack spec) of paper case S17 at lattice size n, with [section.key] changes."""
    from hmpnm.case import paper

    return scene_of(paper("S17").replace(**{"network.n": n, **changes}))


def inlet_load(net, spec, fraction: float):
    """Grain forces (N) of pore pressures decaying from the inlet, scaled so the
    largest pore push is ``fraction``·F0."""
    import numpy as np

    from hmpnm import physics

    d = np.hypot(*(net.pore_coords - net.pore_coords[net.inlet]).T)
    p = fraction * spec.confining_force / (2 * spec.radius**2) * np.exp(-d / (4 * spec.radius))
    return physics.pore_forces(p, net.pore_particles, spec.radius, net.n_particles)


def stalling(fraction: float, steps: int, **options):
    """S17's n = 8 pack under an inlet load of ``fraction``·F0 on an entered `contact`
    backend (the caller exits it) with Newton allowed one iteration and no load
    halving (so the relaxation runs), marked every ``steps`` steps and asked to fall
    10⁹-fold between marks: it stalls at its first mark, short of the equilibrium,
    with contacts sliding.  The damped dynamics after it is off unless
    ``dynamic_steps`` is given.  Returns (backend, spec, inlet load N)."""
    from hmpnm.backends import get

    net, spec = scene(8)
    options = {"dynamic_steps": 0, **options}
    be = get("contact")(
        max_newton=1, max_halvings=0, relax_steps=steps, relax_progress=1e-9, **options
    )
    be.__enter__()
    be.build(spec)
    f = inlet_load(net, spec, fraction)
    be.apply_forces(f)
    return be, spec, f


def assert_equilibrium_of_the_reference_law(be, spec, load, rel: float) -> None:
    """The unbalanced force recomputed by the reference contact law (numpy, not the
    compiled kernel the solver tests) from ``be``'s committed state under ``load``
    (N, (Nq, 2)) is below ``rel``·F0 on every free DOF, with no contact above the
    Coulomb cap (|Ft| ≤ μFn (1 + 1e-12)) and some on it, and every pair of grains
    that overlaps in ``be``'s contact list.  For a pack without walls (the
    lattice's supports)."""
    import numpy as np

    from hmpnm.backends.contact_law import contact_state, generalized_forces
    from hmpnm.physics.contact import mindlin_shear_modulus

    x, phi, ci, cj, s_hist = be.positions(), be._phi, be._ci, be._cj, be._s
    st = contact_state(
        x, phi, ci, cj, x[cj] - x[ci], be._lever_sum(phi), s_hist, radius=spec.radius,
        modulus=spec.effective_modulus,
        shear_modulus=mindlin_shear_modulus(spec.effective_modulus, spec.poisson_ratio),
        friction=spec.friction_coefficient, tangent=False,
    )  # fmt: skip
    r = generalized_forces(st, ci, cj, spec.n_particles)
    r[:, :2] += load
    held = spec.fixed[:, 0] & spec.fixed[:, 1]
    free = np.column_stack([~spec.fixed, ~held])
    assert np.abs(r[free]).max() <= rel * spec.confining_force
    cap = spec.friction_coefficient * st["fn"]
    assert np.count_nonzero(np.abs(st["ft"]) >= cap * (1 - 1e-9)) > 0  # sliding
    assert np.all(np.abs(st["ft"]) <= cap * (1 + 1e-12))
    a = spec.radius
    dist = np.hypot(*(x[:, None, :] - x[None, :, :]).transpose(2, 0, 1))
    i, j = np.nonzero(np.triu(dist < 2 * a, k=1))
    listed = set(zip(np.minimum(ci, cj).tolist(), np.maximum(ci, cj).tolist(), strict=True))
    assert set(zip(i.tolist(), j.tolist(), strict=True)) <= listed


def relaxed(names, spec, forces) -> dict:
    """{backend: (displacements (Nq, 2) m, SolveInfo)} of one solve under ``forces``."""
    from hmpnm.backends import get

    out = {}
    for name in names:
        with get(name)() as be:
            be.build(spec)
            be.apply_forces(forces)
            info = be.solve()
            out[name] = (be.positions() - spec.positions, info)
    return out


def run_cli(
    *args: str, cwd: Path | None = None, timeout: float = 600
) -> subprocess.CompletedProcess:
    """Run ``python -m hmpnm ARGS`` in a fresh process, capturing its output (warnings
    are not silenced: a warning on stderr is part of what a user sees)."""
    env = dict(os.environ)
    return subprocess.run(
        [sys.executable, "-m", "hmpnm", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=env,
        timeout=timeout,
    )


@pytest.fixture
def cli():
    return run_cli


def _engine_missing(marker: str) -> str | None:
    """Why an engine marker's engine is absent here (None if present).  Only an engine
    that is not installed skips; a backend that fails to import is a failure."""
    from hmpnm.backends import get

    if marker == "requires_cholmod":
        from hmpnm.backends import _cholmod

        return None if _cholmod.available() else "scikit-sparse (CHOLMOD) is not installed"
    name = {"requires_yade": "yade", "requires_liggghts": "liggghts"}[marker]
    cls = get(name)
    return None if cls.available() else cls.unavailable_reason()


def pytest_report_header(config):
    """Whether numpy dispatches to its AVX-512 kernels: the paths the tests pin that
    follow round-off were measured at the AVX2 level, which scripts/test.sh sets."""
    try:
        from numpy._core._multiarray_umath import __cpu_features__ as features
    except ImportError:  # numpy < 2
        from numpy.core._multiarray_umath import __cpu_features__ as features
    avx512 = bool(features.get("AVX512_SKX"))
    core = os.environ.get("OPENBLAS_CORETYPE", "auto")
    line = f"numpy AVX-512 kernels: {'on' if avx512 else 'off'}; OPENBLAS_CORETYPE: {core}"
    if avx512:
        line += " (pinned round-off paths are AVX2's: run sh scripts/test.sh)"
    return line


def pytest_collection_modifyitems(config, items):
    """Skip requires_yade / requires_liggghts / requires_cholmod tests only where the
    engine or library is absent."""
    reasons: dict[str, str | None] = {}
    for item in items:
        for marker in ("requires_yade", "requires_liggghts", "requires_cholmod"):
            if item.get_closest_marker(marker):
                if marker not in reasons:
                    reasons[marker] = _engine_missing(marker)
                if reasons[marker]:
                    item.add_marker(pytest.mark.skip(reason=f"{marker}: {reasons[marker]}"))


def assert_png_not_blank(
    path: Path, min_w: int = 600, min_h: int = 400, min_ink: float = 0.03, min_colours: int = 30
) -> None:
    """The PNG exists, has a real size and real content: more than ``min_colours``
    distinct colours and a share above ``min_ink`` of non-white pixels."""
    import numpy as np
    from matplotlib import image

    img = image.imread(path)
    h, w = img.shape[:2]
    assert w >= min_w and h >= min_h, (path, w, h)
    rgb = img[..., :3]
    assert np.mean(np.any(rgb < 0.95, axis=-1)) > min_ink, path
    assert len(np.unique((rgb * 255).astype(int).reshape(-1, 3), axis=0)) > min_colours, path
