"""The contact backend's law over arrays: every contact's Hertz–Mindlin forces,
their tangent and the generalized forces on the grains (MODEL.md §11, per-grain
radii as LIGGGHTS and YADE do for polydisperse packs), SI units."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import scipy.sparse.linalg as spla
from numba import njit

from ..physics.contact import hertz_force, hertz_stiffness
from .base import FloatArray

OPEN, STICK, SLIDE = 0, 1, 2


class Evaluation(NamedTuple):
    """The pack at a trial state under a load (the compiled residual kernel)."""

    residual: FloatArray
    """Unbalanced force on every DOF (3·Nq: N, N, N·m)."""
    status: np.ndarray
    """Each contact's OPEN, STICK or SLIDE."""
    slip: FloatArray
    """Each contact's tangential history s there, m."""
    max_overlap: float
    """The largest overlap, m."""


class Trial(NamedTuple):
    """A Newton step taken: the new state and its :class:`Evaluation`'s fields."""

    x: FloatArray
    phi: FloatArray
    residual: FloatArray
    status: np.ndarray
    slip: FloatArray
    max_overlap: float


def eigenvalues_near_zero(sym, kn0: float, vectors: bool = False):
    """The 6 eigenvalues (and with ``vectors`` their eigenvectors) of the symmetric
    tangent ``sym`` nearest a small negative shift (−10⁻³·kn0), by ARPACK from a
    fixed start vector (its own is random: same state, same answer).  Raises what
    eigsh raises (RuntimeError, ArpackError)."""
    return spla.eigsh(
        sym, k=min(6, sym.shape[0] - 1), sigma=-1e-3 * kn0, which="LM",
        return_eigenvectors=vectors,
        v0=np.random.default_rng(0).standard_normal(sym.shape[0]),
    )  # fmt: skip


class Attempt(NamedTuple):
    """What one Newton solve or relaxation ended with."""

    converged: bool
    x: FloatArray
    """Grain positions, m (Nq, 2)."""
    phi: FloatArray
    """Grain rotations, rad."""
    status: np.ndarray
    slip: FloatArray
    max_overlap: float
    """The largest overlap, m."""
    iterations: int
    residual: float
    """The largest unbalanced force on a free DOF, N."""


class Shifted(NamedTuple):
    """The relaxation's shifted tangent K + c·I on every free DOF."""

    matrix: Any
    """K + c·I (CSC)."""
    symmetric: Any
    """Its symmetric part (CSC)."""
    dofs: np.ndarray


class Tangent(NamedTuple):
    """The free DOFs' tangent stiffness and where it was assembled."""

    matrix: Any
    """K = −∂f/∂q on ``dofs`` (CSC)."""
    dofs: np.ndarray
    state: dict[str, Any] | None
    """The contact state it was assembled from (its "J" the pair Jacobians), if kept."""


@dataclass(frozen=True)
class PairConstants:
    """Per-contact constants of the law for contacts (ci, cj), SI units."""

    reach: FloatArray
    """a_i + a_j, m: the centre distance below which the pair overlaps."""
    radius_eq: FloatArray
    """2R* = 2 a_i a_j / (a_i + a_j), m: the radius of the equal-grain pair with the
    same R* (exactly a_i where a_i == a_j)."""
    lever_i: FloatArray
    """a_i / ā: grain i's contact-point lever arm in units of the φ length ā."""
    lever_j: FloatArray
    """a_j / ā."""
    c_hertz: FloatArray
    """(4/3) E* √R*, Pa·m^½: Fn = c_hertz δ^{3/2}."""
    c_mindlin: FloatArray
    """8 G* √R*, Pa·m^½: kt = c_mindlin √δ."""


def pair_constants(
    radii: FloatArray,
    ci: np.ndarray,
    cj: np.ndarray,
    *,
    length: float,
    modulus: float,
    shear_modulus: float,
) -> PairConstants:
    """The law's constants of every contact from the grain radii (m); ``length`` ā
    (m) is the one length φ = ā·θ is scaled by."""
    ai, aj = radii[ci], radii[cj]
    reach = ai + aj
    # where the radii are equal, R* = a/2 exactly: the equal-grain law's arithmetic
    with np.errstate(divide="ignore", invalid="ignore"):
        radius_eq = np.where(ai == aj, ai, 2.0 * ai * aj / reach)
    return PairConstants(
        reach=reach,
        radius_eq=radius_eq,
        lever_i=ai / length,
        lever_j=aj / length,
        c_hertz=4.0 / 3.0 * modulus * np.sqrt(radius_eq / 2.0),
        c_mindlin=8.0 * shear_modulus * np.sqrt(radius_eq / 2.0),
    )


def lever_sum(phi: FloatArray, ci: np.ndarray, cj: np.ndarray, pc: PairConstants) -> FloatArray:
    """(a_i θ_i + a_j θ_j) / ā of every contact from φ = ā·θ (m)."""
    return pc.lever_i * phi[ci] + pc.lever_j * phi[cj]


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
    radii: FloatArray | None = None,
    pairs: PairConstants | None = None,
    slide_sign: FloatArray | None = None,
) -> dict[str, Any]:
    """Forces (and optionally the 6×6 tangent blocks) of every contact.

    x (Nq, 2) m, phi (Nq,) m (ā·θ, ā = ``radius``); ci, cj (Nc,) grain indices;
    d_ref (Nc, 2) m, phi_ref (Nc,) m (:func:`lever_sum` at the reference state) and
    s_ref (Nc,) m the committed state; ``radii`` (Nq,) m the grain radii (None: all
    ``radius``) or their ``pairs`` constants.  Returns Fn, Ft (N), s (the history to
    commit), status (OPEN/STICK/SLIDE), overlap (m), n, t, the lever arms a_i/ā and
    a_j/ā, and with ``tangent`` J (Nc, 6, 6): the derivative of the generalized
    contact forces (f_i, −(a_i/ā)Ft, f_j, −(a_j/ā)Ft) on DOFs (x_i, y_i, φ_i, x_j,
    y_j, φ_j); with ``elastic`` sliding contacts take the sticking tangent (kt at
    their capped history) instead.  ``slide_sign`` (Nc,) fixes the stick/slide set
    instead of the Coulomb test: a closed contact slides with Ft = −σ·μFn where its
    σ is ±1 and sticks where it is 0 (an active-set solve's frozen set)."""
    if pairs is None:
        r = np.full(x.shape[0], float(radius)) if radii is None else np.asarray(radii, float)
        pairs = pair_constants(
            r, ci, cj, length=radius, modulus=modulus, shear_modulus=shear_modulus
        )
    ae, li, lj = pairs.radius_eq, pairs.lever_i, pairs.lever_j
    d = x[cj] - x[ci]
    length = np.hypot(d[:, 0], d[:, 1])
    nrm = d / length[:, None]
    tng = np.column_stack([-nrm[:, 1], nrm[:, 0]])
    delta = pairs.reach - length
    closed = delta > 0.0
    dd = d - d_ref
    s_trial = s_ref + np.einsum("ij,ij->i", dd, tng) - (li * phi[ci] + lj * phi[cj] - phi_ref)
    # hertz_force(δ, E*, 2R*) is Hertz with R* (its radius argument is an equal pair's)
    fn = np.where(closed, hertz_force(delta, modulus, ae), 0.0)
    kn = np.where(closed, hertz_stiffness(delta, modulus, ae), 0.0)
    kt = np.where(closed, 8.0 * shear_modulus * np.sqrt(ae / 2.0 * np.maximum(delta, 0.0)), 0.0)
    if friction > 0.0:
        cap = friction * fn
        ft = -kt * s_trial
        if slide_sign is None:
            slide = closed & (np.abs(ft) > cap)
            sig = np.sign(s_trial)
        else:
            slide = closed & (slide_sign != 0.0)
            sig = np.asarray(slide_sign, dtype=float)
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
        "lever_i": li,
        "lever_j": lj,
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
    b = h_phi[:, None] * tng  # d(Ft t)/dφ_i = (a_i/ā)·b, d(Ft t)/dφ_j = (a_j/ā)·b
    bi, bj = li[:, None] * b, lj[:, None] * b
    nc = len(ci)
    jac = np.zeros((nc, 6, 6))
    # rows f_i (0,1), m_i (2), f_j (3,4), m_j (5); cols x_i, y_i, φ_i, x_j, y_j, φ_j
    jac[:, 3:5, 0:2] = -amat
    jac[:, 3:5, 3:5] = amat
    jac[:, 3:5, 2] = bi
    jac[:, 3:5, 5] = bj
    jac[:, 0:2, 0:2] = amat
    jac[:, 0:2, 3:5] = -amat
    jac[:, 0:2, 2] = -bi
    jac[:, 0:2, 5] = -bj
    for row, lev in ((2, li), (5, lj)):
        jac[:, row, 0:2] = lev[:, None] * g
        jac[:, row, 3:5] = -(lev[:, None] * g)
        jac[:, row, 2] = -(lev * li * h_phi)
        jac[:, row, 5] = -(lev * lj * h_phi)
    out["J"] = jac
    return out


def generalized_forces(
    state: dict[str, Any], ci: np.ndarray, cj: np.ndarray, nq: int
) -> FloatArray:
    """The contact forces on every grain as (Nq, 3): fx, fy and torque / ā (N); the
    torque of a contact is −a_i·Ft on i and −a_j·Ft on j."""
    fj = state["fn"][:, None] * state["n"] + state["ft"][:, None] * state["t"]
    out = np.zeros((nq, 3))
    np.add.at(out[:, 0:2], cj, fj)
    np.add.at(out[:, 0:2], ci, -fj)
    np.add.at(out[:, 2], ci, -(state["lever_i"] * state["ft"]))
    np.add.at(out[:, 2], cj, -(state["lever_j"] * state["ft"]))
    return out


@njit(cache=True)
def residual_kernel(
    x,
    phi,
    ci,
    cj,
    d_ref,
    phi_ref,
    s_ref,
    load,
    reach,
    lever_i,
    lever_j,
    c_hertz,
    c_mindlin,
    mu,
    r,
    s_out,
    status,
):  # pragma: no cover
    """Compiled twin of :func:`contact_state` + :func:`generalized_forces` without the
    tangent: fills r (3·Nq: load + contact forces, torque / ā), the history s_out and
    status; returns the largest overlap.  reach, lever_i, lever_j, c_hertz, c_mindlin:
    the contacts' :class:`PairConstants`."""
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
        delta = reach[c] - length
        hmax = max(hmax, delta)
        if delta <= 0.0:
            s_out[c] = 0.0
            status[c] = OPEN
            continue
        sq = np.sqrt(delta)
        fn = c_hertz[c] * delta * sq
        ft = 0.0
        st = STICK
        if mu > 0.0:
            tx = -ny
            ty = nx
            s = (
                s_ref[c]
                + (dx - d_ref[c, 0]) * tx
                + (dy - d_ref[c, 1]) * ty
                - (lever_i[c] * phi[i] + lever_j[c] * phi[j] - phi_ref[c])
            )
            kt = c_mindlin[c] * sq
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
        r[3 * i + 2] -= lever_i[c] * ft
        r[3 * j + 2] -= lever_j[c] * ft
    return hmax


@njit(cache=True)
def tangent_kernel(
    x, phi, ci, cj, d_ref, phi_ref, s_ref, reach, radius_eq, lever_i, lever_j,
    modulus, shear_modulus, mu, elastic, jac,
):  # fmt: skip  # pragma: no cover
    """Compiled twin of :func:`contact_state`'s tangent: fills jac (Nc, 6, 6) with J,
    the same law, the same branches (its oracle: ``contact_state(..., tangent=True)``)."""
    for c in range(ci.shape[0]):
        i = ci[c]
        j = cj[c]
        dx = x[j, 0] - x[i, 0]
        dy = x[j, 1] - x[i, 1]
        length = np.sqrt(dx * dx + dy * dy)
        nx = dx / length
        ny = dy / length
        tx = -ny
        ty = nx
        delta = reach[c] - length
        li = lever_i[c]
        lj = lever_j[c]
        for a in range(6):
            for b in range(6):
                jac[c, a, b] = 0.0
        if not delta > 0.0:
            continue  # open: no force, no stiffness
        ae = radius_eq[c]
        ddx = dx - d_ref[c, 0]
        ddy = dy - d_ref[c, 1]
        s_trial = s_ref[c] + ddx * tx + ddy * ty - (li * phi[i] + lj * phi[j] - phi_ref[c])
        fn = (4.0 / 3.0) * modulus * np.sqrt(ae / 2.0) * delta**1.5
        kn = 2.0 * modulus * np.sqrt(ae * delta / 2.0)
        kt = 8.0 * shear_modulus * np.sqrt(ae / 2.0 * delta)
        slide = False
        ft = 0.0
        s_new = 0.0
        sig = 0.0
        if mu > 0.0:
            cap = mu * fn
            ft = -kt * s_trial
            slide = abs(ft) > cap
            sig = np.sign(s_trial)
            s_new = s_trial
            if slide:
                ft = -sig * cap
                s_new = -ft / kt if kt > 0 else 0.0
        stick = mu > 0.0 and (not slide or elastic)
        if elastic:
            slide = False
        dkt = 0.5 * kt / max(delta, 1e-300)
        fac = 1.0 - (ddx * nx + ddy * ny) / length
        gx = 0.0
        gy = 0.0
        if stick:
            gx = dkt * s_new * nx - kt * fac * tx
            gy = dkt * s_new * ny - kt * fac * ty
        elif slide:
            gx = mu * sig * kn * nx
            gy = mu * sig * kn * ny
        h_phi = kt if stick else 0.0
        fl = fn / length
        tl = ft / length
        # A = d(Fn n + Ft t)/dd = −kn nnᵀ + (Fn/L) ttᵀ + t gᵀ − (Ft/L) n tᵀ
        a00 = -kn * nx * nx + fl * tx * tx + tx * gx - tl * nx * tx
        a01 = -kn * nx * ny + fl * tx * ty + tx * gy - tl * nx * ty
        a10 = -kn * ny * nx + fl * ty * tx + ty * gx - tl * ny * tx
        a11 = -kn * ny * ny + fl * ty * ty + ty * gy - tl * ny * ty
        bx = h_phi * tx
        by = h_phi * ty
        amat = ((a00, a01), (a10, a11))
        bb = (bx, by)
        for r in range(2):
            for q in range(2):
                jac[c, 3 + r, q] = -amat[r][q]
                jac[c, 3 + r, 3 + q] = amat[r][q]
                jac[c, r, q] = amat[r][q]
                jac[c, r, 3 + q] = -amat[r][q]
            jac[c, 3 + r, 2] = li * bb[r]
            jac[c, 3 + r, 5] = lj * bb[r]
            jac[c, r, 2] = -(li * bb[r])
            jac[c, r, 5] = -(lj * bb[r])
        for row, lev in ((2, li), (5, lj)):
            jac[c, row, 0] = lev * gx
            jac[c, row, 1] = lev * gy
            jac[c, row, 3] = -(lev * gx)
            jac[c, row, 4] = -(lev * gy)
            jac[c, row, 2] = -(lev * li * h_phi)
            jac[c, row, 5] = -(lev * lj * h_phi)


def slide_set(status: np.ndarray, slip: FloatArray) -> FloatArray:
    """The stick/slide set an evaluation shows, as :func:`contact_state`'s
    ``slide_sign``: σ = sign(s) where a contact slides (its history s = σ·μFn/kt),
    0 elsewhere."""
    return np.where(status == SLIDE, np.sign(slip), 0.0)


def newton_step(dq: np.ndarray, a_min: float) -> np.ndarray | None:
    """A Newton update (3 per grain, flat) as (N, 3), scaled down to a largest
    component of half the smallest radius ``a_min`` (m): a longer step is no Newton
    step; None where it is not finite."""
    step = float(np.abs(dq).max())
    if not np.isfinite(step):
        return None
    if step > 0.5 * a_min:
        dq = dq * (0.5 * a_min / step)
    return dq.reshape(-1, 3)
