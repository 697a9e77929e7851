"""Central finite differences of the force kernel: the reference every analytic matrix and
vector of :mod:`thesis_repro.analysis.matrices` is checked against (Eqs. 3.20, 3.16, 4.15).

Each probe displaces the state, evaluates ``evaluate_forces(..., dq=displacement,
update=False)`` (so xi_T is advanced by the kernel's own increment rule, with n at the displaced
position, and the stored state is untouched) at zero velocity (no dissipative forces), and
restores the state.  The affine step is x_i += dgamma y_i, offset += dgamma L with xi_T kept
(SPEC §2).  :func:`fd_error_bound` is the a-priori error of :func:`jacobian_fd`;
:func:`block_errors` compares two Jacobians block type by block type (App. B).
"""
from __future__ import annotations

import warnings

import numpy as np
import scipy.sparse as sp

from thesis_repro.analysis.contacts import contact_geometry
from thesis_repro.kernel.geometry import lees_edwards_separation
from thesis_repro.kernel.integrate import _check_dt, evaluate_forces
from thesis_repro.kernel.model import ContactModel

__all__ = ["jacobian_fd", "affine_force_derivative_fd", "stress_gradient_fd",
           "affine_rigidity_fd", "fd_error_bound", "block_errors", "BLOCK_NAMES"]

_SIGMA = {"xy": "sigma_xy", "sym": "sigma_sym"}


def _check_model(model):
    if not isinstance(model, ContactModel):
        raise ValueError(f"model must be a ContactModel, got {type(model).__name__}")


def _check_h(h):
    """Finite-difference step: a finite float in (0, 1e-2] [d or strain]."""
    h = _check_dt(h, "h")
    if h > 1e-2:
        raise ValueError(f"h must lie in (0, 1e-2], got {h}")
    return h


def _check_stress(stress):
    if stress not in _SIGMA:
        raise ValueError(f"stress must be one of {tuple(_SIGMA)}, got {stress!r}")
    return _SIGMA[stress]


def _probe(p, model, dq=None, dgamma=0.0):
    """F~ (3N,) and the kernel's observables at q + dq (xi_T advanced by the kernel's rule) or
    after an affine step dgamma (xi_T kept); the state of ``p`` is restored."""
    q0 = p.q.copy()
    g0 = p.gamma
    n = p.n
    try:
        if dq is not None:
            p.q += dq
        if dgamma:
            p.q[:, 0] += dgamma * q0[:, 1]
            p.gamma = g0 + dgamma
        F, obs = evaluate_forces(p, model, v=np.zeros((n, 3)), dq=dq, update=False)
    finally:
        p.q[:] = q0
        p.gamma = g0
    return F.ravel(), obs


def _affine_probe(packing, model, h):
    p = packing.copy()
    p.ensure_contacts()
    return _probe(p, model, dgamma=h), _probe(p, model, dgamma=-h)


def affine_force_derivative_fd(packing, model: ContactModel, h: float = 1e-7) -> np.ndarray:
    """b = dF~/dgamma of the affine step by a central difference with strain step h, (3N,)
    [force]; reference of :func:`thesis_repro.analysis.matrices.affine_force_derivative`.

    Parameters
    ----------
    packing : Packing
        The state (positions [d], history xi_T [d]); copied, never modified.
    model : ContactModel
        Contact law of the force kernel.
    h : float
        Strain step of the central difference [dimensionless], in (0, 1e-2].

    Returns
    -------
    ndarray (3N,)
        dF~/dgamma [force] per unit strain, order [x_0, y_0, l_0, ...].
    """
    _check_model(model)
    h = _check_h(h)
    (Fp, _), (Fm, _) = _affine_probe(packing, model, h)
    return (Fp - Fm) / (2.0 * h)


def affine_rigidity_fd(packing, model: ContactModel, h: float = 1e-7, stress: str = "xy"
                       ) -> float:
    """G_A = d sigma / dgamma along the affine step (xi_T kept) by a central difference of the
    kernel's stress (Eq. 3.16 ``"xy"`` or 4.15 ``"sym"``) [force/d].

    Parameters
    ----------
    packing : Packing
        The state (positions [d], history xi_T [d]); copied, never modified.
    model : ContactModel
        Contact law of the force kernel.
    h : float
        Strain step of the central difference [dimensionless], in (0, 1e-2].
    stress : {"xy", "sym"}
        sigma_xy of Eq. (3.16) or the symmetrised stress of Eq. (4.15).

    Returns
    -------
    float
        G_A [force/d]; reference of :func:`thesis_repro.analysis.matrices.affine_rigidity`.
    """
    _check_model(model)
    key = _check_stress(stress)
    h = _check_h(h)
    (_, op), (_, om) = _affine_probe(packing, model, h)
    return (op[key] - om[key]) / (2.0 * h)


def stress_gradient_fd(packing, model: ContactModel, h: float = 1e-7, stress: str = "xy"
                       ) -> np.ndarray:
    """s = d sigma / dq (3N,) by central differences of the kernel's stress, xi_T advanced by
    the kernel's rule (dense loop over 3N coordinates) [force/d^2].

    Parameters
    ----------
    packing : Packing
        The state (positions [d], history xi_T [d]); copied, never modified.
    model : ContactModel
        Contact law of the force kernel.
    h : float
        Displacement of each coordinate [d], in (0, 1e-2].
    stress : {"xy", "sym"}
        sigma_xy of Eq. (3.16) or the symmetrised stress of Eq. (4.15).

    Returns
    -------
    ndarray (3N,)
        d sigma / dq [force/d^2]; reference of :func:`thesis_repro.analysis.matrices.stress_gradient`.
    """
    _check_model(model)
    key = _check_stress(stress)
    h = _check_h(h)
    n = packing.n
    p = packing.copy()
    p.ensure_contacts()
    s = np.empty(3 * n)
    for cidx in range(3 * n):
        d = np.zeros((n, 3))
        d.flat[cidx] = h
        _, op = _probe(p, model, dq=d)
        _, om = _probe(p, model, dq=-d)
        s[cidx] = (op[key] - om[key]) / (2.0 * h)
    return s


def jacobian_fd(packing, model: ContactModel, h: float = 1e-7, dofs=None) -> np.ndarray:
    """Dense J = -dF~/dq [force/d] by central differences of the force kernel (Eq. 3.20;
    reference, N <~ 128).

    Each coordinate c is displaced by +-h (the exactly representable displacement
    (q_c + h) - q_c is used); ``evaluate_forces`` is called with ``dq`` = that displacement and
    ``update=False``, so xi_T is advanced by the kernel's own increment rule with n at the
    displaced position; velocities are zero (no dissipative forces).

    The differences are only meaningful where no pair opens or closes within +-h: a
    ``RuntimeWarning`` is issued when some candidate pair has |r_ij - (d_i+d_j)/2| < 4 h
    (force-balanced Hertz packings can hold contacts with xi_N ~ (F_Th/k_N)^{2/3} ~ 1e-9).

    Error (derived in tests/test_matrices.py): truncation h^2/6 max|F'''| plus round-off
    ~ eps sum|f|/h per element.

    Parameters
    ----------
    packing : Packing
        The state (positions [d], history xi_T [d]); copied, never modified.
    model : ContactModel
        Contact law of the force kernel.
    h : float
        Displacement [d], in (0, 1e-2].
    dofs : sequence of int, optional
        Flat indices 3 i + alpha of the columns to compute (default: all 3N).

    Returns
    -------
    ndarray (3N, len(dofs))
    """
    _check_model(model)
    h = _check_h(h)
    p = packing.copy()
    p.ensure_contacts()
    n = p.n
    c = p.contacts
    if len(c.pi):
        rx, ry, _, _ = lees_edwards_separation(p.q, c.pi, c.pj, p.L, p.offset)
        gap = np.abs(np.hypot(rx, ry) - 0.5 * (p.diam[c.pi] + p.diam[c.pj]))
        if gap.min() < 4 * h:
            warnings.warn(f"a pair is within {gap.min():.1e} d of opening/closing, closer than "
                          f"4 h = {4 * h:.1e}: its finite differences straddle the contact "
                          "switch and are not a derivative", RuntimeWarning, stacklevel=2)
    q0 = p.q.ravel().copy()
    cols = range(3 * n) if dofs is None else [int(d) for d in dofs]
    for d in cols:
        if not (0 <= d < 3 * n):
            raise ValueError(f"dofs must lie in [0, {3 * n}), got {d}")
    J = np.empty((3 * n, len(cols)))
    for col, cidx in enumerate(cols):
        hp = (q0[cidx] + h) - q0[cidx]
        hm = q0[cidx] - (q0[cidx] - h)
        d = np.zeros((n, 3))
        d.flat[cidx] = hp
        Fp, _ = _probe(p, model, dq=d)
        d.flat[cidx] = -hm
        Fm, _ = _probe(p, model, dq=d)
        J[:, col] = -(Fp - Fm) / (hp + hm)
    return J


def fd_error_bound(packing, model: ContactModel, h: float = 1e-7) -> float:
    """A priori bound on max|J_fd - J| [force/length] for :func:`jacobian_fd` with step h.

    Central differences of F~ along one coordinate: error <= h^2/6 max|d^3 F~/dq^3| + R/h with
    R the absolute round-off of one evaluation of an entry of F~.

    Third derivative, per contact (e = |e0|; derivatives of n bounded as |d^m n| <= c_m / r^m
    with c_1 = 1, c_2 = 3, c_3 = 15):

    * normal force f_N(xi_N) n: |f_N'''| + 3 |f_N''| / r + 9 f_N' / r^2 + 15 f_N / r^3 with
      f_N''' = (3/8) k_N xi_N^{-3/2}, f_N'' = (3/4) k_N xi_N^{-1/2} (Hertz; both 0 for Hooke);
    * tangential force k_e(xi_N) e(q), with |e'| <= 1 + 2e/r and |e''|, |e'''| <= 15 (1+e)/r^m:
      |k_e'''| e + 3 |k_e''| (1 + 2e/r) + 45 |k_e'| (1+e)/r + 15 k_e (1+e)/r^2, where
      k_e' = k_T/(2 xi_N^{1/2}), k_e'' = k_T/(4 xi_N^{3/2}), k_e''' = 3 k_T/(8 xi_N^{5/2}) for
      the Hertz-scaled spring (all 0 for the linear one); the rotational entry f_T . u obeys
      the same bound (|u| = 1, derivatives of u as those of n).

    An entry of F~ sums the contacts of one grain: T = max_i sum_{p at i} t_p.  Round-off: each
    contact term carries a relative error of a few eps (sqrt, products, the sum over <= z terms:
    8 eps |f|), and the separation r_ij is computed with an absolute error
    <= eps max(L, |q|max) (the Lees–Edwards wrap handles values of size L), which moves the force
    by that times the contact stiffness k_p = f_N' + f_N / r + k_e (1 + e/r) + |k_e'| e.  Hence
    R = max_i sum_{p at i} (8 eps |f_p| + eps max(L, |q|) k_p), counted for both evaluations.

    Parameters
    ----------
    packing : Packing
        The state (positions [d], history xi_T [d]).
    model : ContactModel
        Contact law of the force kernel.
    h : float
        Displacement of :func:`jacobian_fd` [d].

    Returns
    -------
    float
        h^2/6 T + 2 R / h [force/d].
    """
    ca = contact_geometry(packing, model)
    if len(ca.r) == 0:
        return 0.0
    eps = np.finfo(float).eps
    xn = np.maximum(ca.xn, 1e-300)
    r = ca.r
    hertz, fric, tang_hertz = model.static_key[:3]
    kn, kt = model.kn, model.kt
    if hertz:
        d3, d2 = 0.375 * kn / xn**1.5, 0.75 * kn / np.sqrt(xn)
    else:
        d3 = d2 = 0.0
    t = d3 + 3.0 * d2 / r + 9.0 * ca.dfn / r**2 + 15.0 * ca.fn / r**3
    stiff = ca.dfn + ca.fn / r
    if fric:
        e = np.hypot(ca.e0[:, 0], ca.e0[:, 1])
        if tang_hertz:
            k1, k2, k3 = 0.5 * kt / np.sqrt(xn), 0.25 * kt / xn**1.5, 0.375 * kt / xn**2.5
        else:
            k1 = k2 = k3 = 0.0
        t = t + (k3 * e + 3.0 * k2 * (1.0 + 2.0 * e / r) + 45.0 * k1 * (1.0 + e) / r
                 + 15.0 * ca.ke * (1.0 + e) / r**2)
        stiff = stiff + ca.ke * (1.0 + e / r) + k1 * e
    fm = np.hypot(ca.f[:, 0], ca.f[:, 1])
    scale = eps * max(float(packing.L), float(np.max(np.abs(packing.q[:, :2]))))
    n = packing.n
    T = np.zeros(n)
    R = np.zeros(n)
    for arr, val in ((T, t), (R, 8.0 * eps * fm + scale * stiff)):
        np.add.at(arr, ca.i, val)
        np.add.at(arr, ca.j, val)
    return float(h * h / 6.0 * T.max() + 2.0 * R.max() / h)


BLOCK_NAMES = ("x", "y", "l")


def block_errors(J, J_ref) -> dict:
    """Largest entry-wise difference per block type, for element-by-element comparisons.

    Parameters
    ----------
    J, J_ref : (3N, 3N) dense or sparse
        E.g. the analytic and the finite-difference Jacobian.

    Returns
    -------
    dict
        ``{(kind, "ab"): (max|J - J_ref|, max|J_ref|)}`` with kind "ii" (diagonal 3x3 blocks) or
        "ij" (off-diagonal blocks) and a, b in x, y, l (row = force component, column =
        coordinate), over the entries of that type.
    """
    A = J.toarray() if sp.issparse(J) else np.asarray(J, dtype=float)
    B = J_ref.toarray() if sp.issparse(J_ref) else np.asarray(J_ref, dtype=float)
    if A.shape != B.shape or A.ndim != 2 or A.shape[0] != A.shape[1] or A.shape[0] % 3:
        raise ValueError(f"J and J_ref must be equal (3N, 3N) matrices, got {A.shape}, {B.shape}")
    n = A.shape[0] // 3
    A4 = A.reshape(n, 3, n, 3)
    B4 = B.reshape(n, 3, n, 3)
    diag = np.eye(n, dtype=bool)
    out = {}
    for a in range(3):
        for b in range(3):
            da = np.abs(A4[:, a, :, b] - B4[:, a, :, b])
            ra = np.abs(B4[:, a, :, b])
            for kind, mask in (("ii", diag), ("ij", ~diag)):
                out[(kind, BLOCK_NAMES[a] + BLOCK_NAMES[b])] = (
                    float(da[mask].max()) if mask.any() else 0.0,
                    float(ra[mask].max()) if mask.any() else 0.0)
    return out
