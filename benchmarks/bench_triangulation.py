"""What the triangulation of a disk pack costs, and whose triangles agree (MODEL.md §12).

Packs of N grains (radii uniform in [0.8, 1.2] mm, centres from a jittered
hexagonal lattice at packing fraction 0.76, then pushed apart until no two grains
overlap by more than 0.1 % of a_min: random, polydisperse, nearly touching).
Timed, best of ``--repeat`` after one warm-up call:

- scipy Delaunay (raw ``scipy.spatial.Delaunay``) and ``triangulate`` unweighted;
- ``triangulate`` regular (the lifted lower hull), polydisperse radii, and with
  all radii equal and ``weighted=True`` (must give the Delaunay triangles);
- CGAL's ``Regular_triangulation_2`` through the ``cgal`` bindings, if installed,
  inserting ``Weighted_point_2(x, a²)``: the insert alone, and with the Python
  conversion both ways (what a caller pays);
- freud's ``locality.Voronoi``, if installed: it takes no radii (no power
  diagram) and works in a periodic box, so it is timed for scale only, once,
  on coordinates in mm (in m its voro++ is ~100× slower still).

Agreement: triangles as sets of sorted index triples (and the hidden grains) of
the regular triangulation against CGAL's, of the equal-radius one against scipy
Delaunay's. Determinism: the digest of ``triangulate``'s arrays in a fresh
process against this one's. Prints a table and writes
docs/data/bench_triangulation.csv.

    python benchmarks/bench_triangulation.py [--sizes 400 2500 10000 100000] [--repeat 3]

Outcome (the committed CSV, on this 2-core machine at load ~6-9): the lifted hull
gives exactly CGAL's triangles and hidden grains at every N, and exactly scipy
Delaunay's triangles with equal radii; it costs what scipy Delaunay costs (~2 s
at 100 000 grains under that load). CGAL's own insert is ~9x faster, but through
its Python bindings (a point object per grain in, a face walk out) the call costs
~4x more than Qhull's, for a 59 MB optional wheel. So hmpnm uses the scipy lifted
hull (scipy is a core dependency) and keeps CGAL as the test's cross-check only.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from _common import best_of, write_rows
from scipy.spatial import Delaunay, cKDTree

from hmpnm.packs.triangulation import Triangulation, boundary_slivers, triangulate

OUT = Path(__file__).resolve().parent.parent / "docs" / "data" / "bench_triangulation.csv"
A_MIN, A_MAX = 0.8e-3, 1.2e-3  # m


def random_pack(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Centres (n, 2) and radii (n,), m: a jittered hexagonal lattice, overlaps relaxed."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(A_MIN, A_MAX, n)
    spacing = np.sqrt(np.pi * np.mean(a**2) / 0.76 / (np.sqrt(3) / 2))
    cols = int(np.ceil(np.sqrt(n * 2 / np.sqrt(3))))
    k = np.arange(n)
    row, col = k // cols, k % cols
    x = np.column_stack([(col + 0.5 * (row % 2)) * spacing, row * spacing * np.sqrt(3) / 2])
    r = 0.3 * spacing * np.sqrt(rng.random(n))
    phi = rng.uniform(0, 2 * np.pi, n)
    x += np.column_stack([r * np.cos(phi), r * np.sin(phi)])
    for _ in range(1000):  # Jacobi pushes: each overlapping pair moves apart by its overlap
        pairs = cKDTree(x).query_pairs(2 * A_MAX, output_type="ndarray")
        d = x[pairs[:, 1]] - x[pairs[:, 0]]
        dist = np.hypot(d[:, 0], d[:, 1])
        over = a[pairs[:, 0]] + a[pairs[:, 1]] - dist
        hit = over > 1e-3 * A_MIN
        if not hit.any():
            break
        push = (0.5 * over[hit] / dist[hit])[:, None] * d[hit]
        dx = np.zeros_like(x)
        np.add.at(dx, pairs[hit, 0], -push)
        np.add.at(dx, pairs[hit, 1], push)
        x += dx
    return x, a


def tri_set(t: np.ndarray) -> set[tuple[int, ...]]:
    return {tuple(r) for r in np.sort(t, axis=1).tolist()}


def digest(t: Triangulation) -> str:
    return hashlib.sha256(t.triangles.tobytes() + t.hidden.tobytes()).hexdigest()[:16]


def cgal_regular(x: np.ndarray, a: np.ndarray):
    """CGAL's regular triangulation: (insert-only seconds, triangles set, hidden set)."""
    from CGAL.CGAL_Kernel import Point_2, Weighted_point_2
    from CGAL.CGAL_Triangulation_2 import Regular_triangulation_2

    wp = [
        Weighted_point_2(Point_2(float(p), float(q)), float(r * r))
        for (p, q), r in zip(x, a, strict=True)
    ]
    rt = Regular_triangulation_2()
    t0 = time.perf_counter()
    rt.insert(wp)
    insert_s = time.perf_counter() - t0
    index = {(float(p), float(q)): i for i, (p, q) in enumerate(x)}

    def idx(v) -> int:
        w = v.point()
        return index[(w.x(), w.y())]

    tris = {tuple(sorted(idx(f.vertex(k)) for k in range(3))) for f in rt.finite_faces()}
    hidden = {idx(v) for v in rt.hidden_vertices()} if rt.number_of_hidden_vertices() else set()
    return insert_s, tris, hidden


def fresh_digest(n: int) -> str:
    """The digest of the regular triangulation of pack n, computed in a new process."""
    code = (
        "import sys; sys.path.insert(0, sys.argv[1]);"
        "from bench_triangulation import random_pack, digest, triangulate;"
        "x, a = random_pack(int(sys.argv[2])); print(digest(triangulate(x, a)))"
    )
    here = str(Path(__file__).resolve().parent)
    out = subprocess.run(
        [sys.executable, "-c", code, here, str(n)], capture_output=True, text=True, check=True
    )
    return out.stdout.strip()


Row = Callable[[str, int, "float | None", str, str], None]


def measure(n: int, repeat: int, row: Row, have_cgal: bool, freud) -> None:
    """Time and cross-check every method on the pack of n grains."""
    x, a = random_pack(n)
    pack_note = f"min gap {_min_gap(x, a) / A_MIN:+.1e} a_min"

    s, d = best_of(lambda: Delaunay(x), repeat)
    s_td, td = best_of(lambda: triangulate(x), repeat)
    same_raw = tri_set(td.triangles) == tri_set(d.simplices)
    row(
        "scipy Delaunay (raw)",
        n,
        s,
        "triangulate delaunay" if same_raw else "DIFFERS",
        f"{len(d.simplices)} triangles; {pack_note}",
    )
    row("triangulate delaunay", n, s_td, "", f"{len(td.triangles)} triangles")

    eq = np.full(n, a.mean())
    s, te = best_of(lambda: triangulate(x, eq, weighted=True), repeat)
    agree = tri_set(te.triangles) == tri_set(td.triangles) and not te.hidden.any()
    row(
        "triangulate regular, equal radii",
        n,
        s,
        "scipy Delaunay" if agree else "DIFFERS from scipy Delaunay",
        "weighted=True, all a_i = mean a",
    )

    s, tr = best_of(lambda: triangulate(x, a), repeat)
    same_run = digest(tr) == fresh_digest(n)
    drop = boundary_slivers(x, tr.triangles, radii=a)
    note = (
        f"{len(tr.triangles)} triangles, {int(tr.hidden.sum())} hidden, "
        f"{int(drop.sum())} boundary slivers; fresh process "
        + ("same arrays" if same_run else "DIFFERENT ARRAYS")
    )
    agrees = "(CGAL absent)"
    if have_cgal:
        insert_s = total_s = float("inf")
        for _ in range(max(1, repeat)):
            t0 = time.perf_counter()
            ins, tris, hidden = cgal_regular(x, a)
            total_s = min(total_s, time.perf_counter() - t0)
            insert_s = min(insert_s, ins)
        ok, diff = _agree(tr, tris, hidden)
        cg = "triangulate regular" if ok else f"DIFFERS ({diff} triangles)"
        row("CGAL Regular_triangulation_2 (insert only)", n, insert_s, cg, f"{len(tris)} triangles")
        row("CGAL Regular_triangulation_2 (+ Python I/O)", n, total_s, cg, "points in, faces out")
        agrees = "CGAL Regular_triangulation_2" if ok else f"DIFFERS from CGAL ({diff})"
    row("triangulate regular (lifted hull)", n, s, agrees, note)

    if have_cgal:
        # Radii times U[0.5, 2.5] (seeded): heavy overlaps empty some power cells,
        # so the hidden grains are compared too.
        big = a * np.random.default_rng(1).uniform(0.5, 2.5, n)
        s, tb = best_of(lambda: triangulate(x, big), repeat)
        _, tris, hidden = cgal_regular(x, big)
        ok, diff = _agree(tb, tris, hidden)
        row(
            "triangulate regular, radii x U[0.5,2.5]",
            n,
            s,
            "CGAL Regular_triangulation_2" if ok else f"DIFFERS from CGAL ({diff})",
            f"{len(tb.triangles)} triangles, {int(tb.hidden.sum())} hidden (CGAL {len(hidden)})",
        )

    s, _ = best_of(lambda: boundary_slivers(x, tr.triangles, radii=a), repeat)
    row("boundary_slivers", n, s, "", f"{int(drop.sum())} dropped")

    if freud is not None:
        mm = x * 1e3
        lo, hi = mm.min(axis=0) - 2 * A_MAX * 1e3, mm.max(axis=0) + 2 * A_MAX * 1e3
        box = freud.box.Box(Lx=hi[0] - lo[0], Ly=hi[1] - lo[1], is2D=True)
        xyz = np.column_stack([mm - 0.5 * (lo + hi), np.zeros(n)])
        s, _ = best_of(lambda: freud.locality.Voronoi().compute((box, xyz)), 1, 0)
        row(
            "freud Voronoi (voro++)",
            n,
            s,
            "n/a",
            f"freud {freud.__version__}: no radii (no power diagram), periodic box only",
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[400, 2500, 10000, 100000])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    try:
        import CGAL.CGAL_Triangulation_2  # noqa: F401

        have_cgal = True
    except ImportError:
        have_cgal = False
    try:
        import freud
    except ImportError:
        freud = None

    rows: list[dict] = []

    def row(method: str, n: int, seconds: float | None, agrees: str, note: str) -> None:
        rows.append(
            {
                "method": method,
                "N": n,
                "seconds": None if seconds is None else float(f"{seconds:.4g}"),
                "agrees_with": agrees,
                "note": note,
                "load_avg_1min": round(os.getloadavg()[0], 2),
            }
        )
        s = "-" if seconds is None else f"{seconds:.4g}"
        print(f"{method:44s} {n:>7d} {s:>9s}  {agrees:28s} {note}", flush=True)

    if not have_cgal:
        row("CGAL Regular_triangulation_2", 0, None, "", "cgal bindings not installed")
    for n in args.sizes:
        measure(n, args.repeat, row, have_cgal, freud)
    write_rows(rows, OUT)
    print(f"wrote {OUT}")


def _agree(t: Triangulation, tris: set, hidden: set) -> tuple[bool, int]:
    """Same triangles and hidden grains as CGAL's, and how many triangles differ."""
    mine = tri_set(t.triangles)
    return mine == tris and set(np.flatnonzero(t.hidden).tolist()) == hidden, len(mine ^ tris)


def _min_gap(x: np.ndarray, a: np.ndarray) -> float:
    pairs = cKDTree(x).query_pairs(2 * A_MAX, output_type="ndarray")
    d = np.hypot(*(x[pairs[:, 1]] - x[pairs[:, 0]]).T)
    return float((d - a[pairs[:, 0]] - a[pairs[:, 1]]).min())


if __name__ == "__main__":
    main()
