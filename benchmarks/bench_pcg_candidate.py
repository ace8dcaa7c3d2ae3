"""Candidates for the per-event refactorization of a coupled run: how much the
conductances change per mechanics step, and what conjugate gradients
preconditioned by a stale factor would cost.

Records every throat's unit-viscosity conductance after each mechanics step of
a coupled run (paper case, spring backend, every event; hooked into
``DynamicDrainage._set_geometry``) and reports:

- the relative change per step over the throats (median, 99.9 % quantile, max)
  and how many throats change at all — a rank-k update of the factor (CHOLMOD
  update/downdate) needs k = the throats that changed;
- for sampled events k0, preconditioned CG on the matrix of step k0 + lag,
  preconditioned by an exact factor of step k0 (with the ``slots`` largest
  changes made exact, as Woodbury terms would), to a relative residual of
  ``--tol``: iterations, mean and max over the samples.  One iteration costs one
  forward/backward solve with the factor plus a matrix product.

The matrix is the network's pressure Laplacian (outlets held, a ground at the
inlet) of the recorded conductances; SciPy's SuperLU stands for the factor
(the iteration count does not depend on which exact factorization is used).

    python benchmarks/bench_pcg_candidate.py [--case S17] [--n 50] [--tol 1e-13]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from _common import write_rows


def record(case) -> np.ndarray:
    """Unit conductances after each mechanics step of a coupled run, (steps, throats)."""
    import hmpnm
    from hmpnm.flow import dynamic

    hist: list[np.ndarray] = []
    cls = dynamic.DynamicDrainage
    orig = cls._set_geometry

    def hook(self, *a, **k):
        orig(self, *a, **k)
        hist.append(self._g_unit.copy())

    cls._set_geometry = hook
    try:
        hmpnm.run(case)
    finally:
        cls._set_geometry = orig
    return np.array(hist)


def pcg_iterations(a, solve, b, tol: float, maxit: int = 100) -> int:
    x = np.zeros_like(b)
    r = b.copy()
    z = solve(r)
    p = z.copy()
    rz = r @ z
    nb = np.linalg.norm(b)
    for k in range(1, maxit + 1):
        ap = a @ p
        alpha = rz / (p @ ap)
        x += alpha * p
        r -= alpha * ap
        if np.linalg.norm(r) <= tol * nb:
            return k
        z = solve(r)
        rz, rz_old = r @ z, rz
        p = z + (rz / rz_old) * p
    return maxit


def main(argv: list[str] | None = None) -> int:
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    from hmpnm import network
    from hmpnm.case import paper

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--case", default="S17")
    parser.add_argument("--n", type=int, default=50)
    parser.add_argument("--tol", type=float, default=1e-13)
    parser.add_argument("--lags", type=int, nargs="+", default=[1, 5, 20])
    parser.add_argument("--slots", type=int, nargs="+", default=[0, 16, 64])
    parser.add_argument("--samples", type=int, default=16)
    parser.add_argument(
        "--out", type=Path, default=Path(__file__).parent / "results" / "bench_pcg_candidate.csv"
    )
    args = parser.parse_args(argv)
    case = paper(args.case).replace(**{"network.n": args.n})
    net = network.from_case(case)
    hist = record(case)
    rel = np.abs(hist[1:] / hist[:-1] - 1.0)
    q = np.quantile(rel, [0.5, 0.999, 1.0], axis=1)
    changed = np.mean(rel > 0.0, axis=1)
    rows = [{
        "what": "relative conductance change per mechanics step", "case": args.case,
        "n": args.n, "steps": rel.shape[0], "throats": rel.shape[1],
        "median_over_throats": float(np.median(q[0])), "q999_over_throats": float(np.median(q[1])),
        "max_over_throats": float(np.median(q[2])), "max_over_run": float(rel.max()),
        "fraction_of_throats_changed": float(np.median(changed)),
    }]  # fmt: skip
    print(
        f"{args.case} n={args.n}: {rel.shape[0]} steps; per step (median over steps) the "
        f"relative change is {rows[0]['median_over_throats']:.2g} (median throat), "
        f"{rows[0]['q999_over_throats']:.2g} (99.9 %), {rows[0]['max_over_throats']:.2g} (max); "
        f"{100 * rows[0]['fraction_of_throats_changed']:.0f} % of throats change"
    )
    n = net.n_pores
    ground = np.zeros(n)
    ground[net.inlet] = 1e-3 * float(np.median(hist[0]))

    def matrix(g):
        return (network.laplacian(net.throat_conns, g, n, net.outlets) + sp.diags(ground)).tocsc()

    b = np.zeros(n)
    b[net.inlet] = 1.0
    top = hist.shape[0] - 1 - max(args.lags)
    starts = np.linspace(0, top, args.samples).astype(int)
    print(f"{'lag':>4} {'exact':>6} {'PCG its mean':>12} {'max':>4}")
    for lag in args.lags:
        for slots in args.slots:
            its = []
            for k0 in starts:
                g0, g1 = hist[k0].copy(), hist[k0 + lag]
                if slots:
                    big = np.argsort(np.abs(g1 / g0 - 1.0))[-slots:]
                    g0[big] = g1[big]
                lu = spla.splu(matrix(g0))
                its.append(pcg_iterations(matrix(g1), lu.solve, b, args.tol))
            rows.append({"what": "PCG, stale factor", "case": args.case, "n": args.n,
                         "lag_steps": lag, "exact_largest_changes": slots, "tol": args.tol,
                         "iterations_mean": float(np.mean(its)), "iterations_max": int(max(its)),
                         "samples": len(its)})  # fmt: skip
            print(f"{lag:>4} {slots:>6} {np.mean(its):>12.1f} {max(its):>4}")
    write_rows(rows, args.out)
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
