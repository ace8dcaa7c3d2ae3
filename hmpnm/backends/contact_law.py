"""The contact backend's law over arrays: every contact's Hertz–Mindlin forces,
their tangent and the generalized forces on the grains (MODEL.md §11), SI units."""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from ..physics.contact import hertz_force, hertz_stiffness
from .base import FloatArray

OPEN, STICK, SLIDE = 0, 1, 2


def contact_state(
    x: FloatArray,
    phi: FloatArray,
    ci: np.ndarray,
    cj: np.ndarray,
    d_ref: FloatArray,
    phi_ref: FloatArray,
    s_ref: FloatArray,
    *,
    radius: float,
    modulus: float,
    shear_modulus: float,
    friction: float,
    tangent: bool,
    elastic: bool = False,
) -> dict[str, Any]:
    """Forces (and optionally the 6×6 tangent blocks) of every contact.

    x (Nq, 2) m, phi (Nq,) m (a·θ); ci, cj (Nc,) grain indices; d_ref (Nc, 2) m,
    phi_ref (Nc,) m (φ_i + φ_j at the reference state) and s_ref (Nc,) m the
    committed state.  Returns Fn, Ft (N), s (the history to commit), status
    (OPEN/STICK/SLIDE), overlap (m), n, t, and with ``tangent`` J (Nc, 6, 6): the
    derivative of the generalized contact forces (f_i, −Ft, f_j, −Ft) on DOFs
    (x_i, y_i, φ_i, x_j, y_j, φ_j); with ``elastic`` sliding contacts take the
    sticking tangent (kt at their capped history) instead."""
    a = radius
    d = x[cj] - x[ci]
    length = np.hypot(d[:, 0], d[:, 1])
    nrm = d / length[:, None]
    tng = np.column_stack([-nrm[:, 1], nrm[:, 0]])
    delta = 2.0 * a - length
    closed = delta > 0.0
    dd = d - d_ref
    s_trial = s_ref + np.einsum("ij,ij->i", dd, tng) - (phi[ci] + phi[cj] - phi_ref)
    fn = np.where(closed, hertz_force(delta, modulus, a), 0.0)
    kn = np.where(closed, hertz_stiffness(delta, modulus, a), 0.0)
    kt = np.where(closed, 8.0 * shear_modulus * np.sqrt(a / 2.0 * np.maximum(delta, 0.0)), 0.0)
    if friction > 0.0:
        cap = friction * fn
        ft = -kt * s_trial
        slide = closed & (np.abs(ft) > cap)
        sig = np.sign(s_trial)
        ft = np.where(slide, -sig * cap, ft)
        with np.errstate(divide="ignore", invalid="ignore"):
            s_new = np.where(slide, np.where(kt > 0, -ft / kt, 0.0), s_trial)
        s_new = np.where(closed, s_new, 0.0)
        ft = np.where(closed, ft, 0.0)
    else:
        slide = np.zeros_like(closed)
        ft = np.zeros_like(fn)
        s_new = np.zeros_like(fn)
        sig = np.zeros_like(fn)
    status = np.where(~closed, OPEN, np.where(slide, SLIDE, STICK))
    out: dict[str, Any] = {
        "fn": fn,
        "ft": ft,
        "s": s_new,
        "status": status,
        "overlap": delta,
        "n": nrm,
        "t": tng,
    }
    if not tangent:
        return out
    stick = closed & (friction > 0.0) & (~slide | elastic)
    if elastic:
        slide = np.zeros_like(slide)
    # dFt/dd (g) and dFt/dφ (hφ); stick: Ft = −kt s, slide: Ft = −μ σ Fn.
    with np.errstate(divide="ignore", invalid="ignore"):
        dkt = np.where(closed, 0.5 * kt / np.maximum(delta, 1e-300), 0.0)  # dkt/dδ
    fac = 1.0 - np.einsum("ij,ij->i", dd, nrm) / length
    g_stick = (dkt * s_new)[:, None] * nrm - (kt * fac)[:, None] * tng
    g_slide = (friction * sig * kn)[:, None] * nrm
    g = np.where(stick[:, None], g_stick, np.where(slide[:, None], g_slide, 0.0))
    h_phi = np.where(stick, kt, 0.0)
    nn = nrm[:, :, None] * nrm[:, None, :]
    tt = tng[:, :, None] * tng[:, None, :]
    nt = nrm[:, :, None] * tng[:, None, :]
    # A = d(Fn n + Ft t)/dd
    amat = (
        -kn[:, None, None] * nn
        + (fn / length)[:, None, None] * tt
        + tng[:, :, None] * g[:, None, :]
        - (ft / length)[:, None, None] * nt
    )
    b = h_phi[:, None] * tng  # d(Ft t)/dφ_i = d(Ft t)/dφ_j
    nc = len(ci)
    jac = np.zeros((nc, 6, 6))
    # rows f_i (0,1), m_i (2), f_j (3,4), m_j (5); cols x_i, y_i, φ_i, x_j, y_j, φ_j
    jac[:, 3:5, 0:2] = -amat
    jac[:, 3:5, 3:5] = amat
    jac[:, 3:5, 2] = b
    jac[:, 3:5, 5] = b
    jac[:, 0:2, 0:2] = amat
    jac[:, 0:2, 3:5] = -amat
    jac[:, 0:2, 2] = -b
    jac[:, 0:2, 5] = -b
    for row in (2, 5):
        jac[:, row, 0:2] = g
        jac[:, row, 3:5] = -g
        jac[:, row, 2] = -h_phi
        jac[:, row, 5] = -h_phi
    out["J"] = jac
    return out


def generalized_forces(state: dict[str, Any], ci: np.ndarray, cj: np.ndarray, nq: int):
    """The contact forces on every grain as (Nq, 3): fx, fy and torque / a (N)."""
    fj = state["fn"][:, None] * state["n"] + state["ft"][:, None] * state["t"]
    out = np.zeros((nq, 3))
    np.add.at(out[:, 0:2], cj, fj)
    np.add.at(out[:, 0:2], ci, -fj)
    np.add.at(out[:, 2], ci, -state["ft"])
    np.add.at(out[:, 2], cj, -state["ft"])
    return out


@njit(cache=True)
def residual_kernel(
    x, phi, ci, cj, d_ref, phi_ref, s_ref, load, a, c_hertz, c_mindlin, mu, r, s_out, status
):  # pragma: no cover
    """Compiled twin of :func:`contact_state` + :func:`generalized_forces` without the
    tangent: fills r (3·Nq: load + contact forces, torque / a), the history s_out and
    status; returns the largest overlap."""
    nq = x.shape[0]
    for k in range(nq):
        r[3 * k] = load[k, 0]
        r[3 * k + 1] = load[k, 1]
        r[3 * k + 2] = 0.0
    hmax = 0.0
    for c in range(ci.shape[0]):
        i = ci[c]
        j = cj[c]
        dx = x[j, 0] - x[i, 0]
        dy = x[j, 1] - x[i, 1]
        length = np.sqrt(dx * dx + dy * dy)
        nx = dx / length
        ny = dy / length
        delta = 2.0 * a - length
        hmax = max(hmax, delta)
        if delta <= 0.0:
            s_out[c] = 0.0
            status[c] = OPEN
            continue
        sq = np.sqrt(delta)
        fn = c_hertz * delta * sq
        ft = 0.0
        st = STICK
        if mu > 0.0:
            tx = -ny
            ty = nx
            s = (
                s_ref[c]
                + (dx - d_ref[c, 0]) * tx
                + (dy - d_ref[c, 1]) * ty
                - (phi[i] + phi[j] - phi_ref[c])
            )
            kt = c_mindlin * sq
            ft = -kt * s
            cap = mu * fn
            if abs(ft) > cap:
                st = SLIDE
                ft = cap if ft > 0.0 else -cap
                s = -ft / kt
            s_out[c] = s
        else:
            s_out[c] = 0.0
        status[c] = st
        fx = fn * nx - ft * ny
        fy = fn * ny + ft * nx
        r[3 * j] += fx
        r[3 * j + 1] += fy
        r[3 * i] -= fx
        r[3 * i + 1] -= fy
        r[3 * i + 2] -= ft
        r[3 * j + 2] -= ft
    return hmax
