"""The spring backend's oracle: Hertz chains solved the obvious, vectorized way."""

from __future__ import annotations

import numpy as np

from ..physics.contact import hertz_overlap


def solve_chains_reference(
    f_free: np.ndarray,
    length: np.ndarray,
    radius: float,
    modulus: float,
    tol: float,
    max_iter: int = 200,
) -> tuple[np.ndarray, np.ndarray, int, float]:
    """The obvious vectorized solve (the test oracle of the spring backend's compiled chain solve).

    f_free: (S, m−2) forces along the chain on its free grains, N; length:
    (S,) held-end distances, m.  Returns (overlaps (S, m−1), contact forces,
    iterations, largest residual force).
    """
    n_chain, n_free = f_free.shape
    s = np.zeros((n_chain, n_free + 1))
    s[:, 1:] = np.cumsum(f_free, axis=1)
    f_min = -s.min(axis=1)
    two_a = 2.0 * radius

    def phi(f0):
        h = hertz_overlap(f0[:, None] + s, modulus, radius)
        return (two_a - h).sum(axis=1), h

    phi_min, _ = phi(f_min)
    opened = phi_min < length
    f0 = f_min.copy()
    lo = f_min.copy()
    hi = np.maximum(2.0 * np.abs(f_min), 1e-30) + 1.0
    while True:
        ph, _ = phi(hi)
        short = (ph > length) & ~opened
        if not short.any():
            break
        hi[short] *= 4.0
    f0 = 0.5 * (lo + hi)
    it = 0
    resid = np.full(n_chain, np.inf)
    resid[opened] = 0.0
    while it < max_iter:
        it += 1
        ph, h = phi(f0)
        g = ph - length
        fk = f0[:, None] + s
        dh = np.where(fk > 0, (2.0 / 3.0) * h / np.where(fk > 0, fk, 1.0), np.inf)
        dphi = -dh.sum(axis=1)
        resid = np.where(opened, 0.0, np.abs(g / dphi))
        if np.all(resid <= tol):
            break
        lo = np.where(g > 0, f0, lo)
        hi = np.where(g < 0, f0, hi)
        newton = f0 - g / dphi
        ok = np.isfinite(newton) & (newton > lo) & (newton < hi)
        f0 = np.where(opened, f_min, np.where(ok, newton, 0.5 * (lo + hi)))
    f0 = np.where(opened, f_min, f0)
    _, h = phi(f0)
    fk = f0[:, None] + s
    if opened.any():
        ph, _ = phi(f_min)
        gap = length - ph
        is_min = np.isclose(
            s, s.min(axis=1, keepdims=True), rtol=0, atol=1e-12 * (1 + np.abs(s).max())
        )
        share = gap / is_min.sum(axis=1)
        h = np.where(opened[:, None] & is_min, -share[:, None], h)
    return h, fk, it, float(resid.max(initial=0.0))
