"""Jacobian, effective Hessian and affine derivatives of the force kernel (Sec. 3.3, App. A, B, E).

Everything here is derived from the force law of :mod:`thesis_repro.forces` itself (the
kernel is the definition of the model), and checked against central differences of that
kernel (:func:`jacobian_fd`, tests/test_matrices.py, chapters/appB_hertz_jacobian.py).

Conventions
-----------
* Variable order of every 3N vector / matrix: ``[x_0, y_0, l_0, x_1, y_1, l_1, ...]`` with
  l_i = d_i theta_i / 2; the generalized force is F~_i = (F^x_i, F^y_i, 2 T_i / d_i).
* ``J = -dF~/dq`` (Eq. 3.20) at the current state with q-dot = 0 (dissipative forces, which
  vanish at the FB state, are omitted; Sec. 3.3).
* ``b = dF~/dgamma`` of the *affine* step x_i += dgamma y_i, offset += dgamma L, xi_T kept (SPEC
  §2).  The linear response of the FB state to a strain step is then ``J u = b`` with
  ``u = dq/dgamma`` the non-affine displacement rate, and
  ``G = dsigma_xy/dgamma = G_A + s . u``, ``s = dsigma_xy/dq`` (:func:`stress_gradient`),
  ``G_A`` = :func:`affine_stress_derivative`.  (Sign check: after the affine step the force is
  b dgamma; a displacement u dgamma adds -J u dgamma; force balance needs J u = b.)

Per-contact derivation (pair p = (i, j), i < j, as stored in ``Contacts``)
--------------------------------------------------------------------------
r = r_i - r_j (minimum image), r = |r|, n = r / r, u = (n^y, -n^x), xi_N = (d_i + d_j)/2 - r,
P = 1 - n n^T.  The kernel evaluates, for a displacement dq since the stored state,

    w   = xi + [dr - (dr . n) n] + u (dl_i + dl_j),   dr = dq_i - dq_j (xy),
    e   = w - (w . n) n       (projection on)   or   e = w   (projection off),
    f   = f_N(xi_N) n - k_e(xi_N) e,     F~_i += (f, f_T . u),   F~_j += (-f, f_T . u),

with n at the displaced position, f_N = k_N xi_N^{3/2} (hertz) or k_N xi_N (hooke),
k_e = k_T xi_N^{1/2} (tangential "hertz") or k_T ("linear").  To first order in
z = (dr, dl) = (dq_i - dq_j, dq_i^l + dq_j^l), using dn = P dr / r, d xi_N = -n . dr and
e0 = e(dq = 0) (= P xi with the projection, xi without):

    de  = P dr + u dl                                  (increment: only for q-derivatives)
          - [n (P xi)^T + (xi . n) P] dr / r           (rotation of the projection; proj only)
    df  = [-f_N' n n^T + (f_N / r) P - k_e A + c_h e0 n^T] dr - k_e u dl,
    d(f_T . u) = u^T [-k_e A + c_h e0 n^T] dr + (P R^T f_T)^T dr / r - k_e dl,

with A the dr-coefficient of de, c_h = k_T / (2 xi_N^{1/2}) for the Hertz-scaled tangential law
(0 for the linear one), R^T f_T = (-f_T^y, f_T^x).  These form the 3x3 contact matrix
K = d(f, f_T . u)/dz.  With D = diag(-1, -1, +1) (j receives -f and +f_T . u, and
dz/dq_j = D):

    J_ii += -K,   J_ij += -K D,   J_ji += -D K,   J_jj += -D K D.

K is symmetric when xi = 0, hence J is symmetric then; the non-symmetric part of J is made only
of the terms linear in xi (the c_h e0 n^T and the projection-rotation terms), the "history
terms".  The columns of x and y translations cancel pairwise, so J e_x = J e_y = 0 (App. A,
Eqs. A.3-A.7).  For the affine step the increment is absent (xi is kept), so b uses K without
the ``P dr`` part of A (``increment=False``).

Corrections to the printed elements of App. B (B.25-B.60), for i != j (the diagonal blocks
follow from A.3 and the rules above), writing xi for the vector xi_T:

* B.26 / B.34: the k_T xi_N^{1/2} term of J^xx_T is -k_T xi_N^{1/2} (n^y)^2 (printed +, while
  B.34, B.44 and the zero-mode condition A.3 require -).
* B.26, B.28, B.32, B.34 (history terms): the correct term is
  +(k_T / 2) xi_N^{-1/2} xi^kappa n^zeta for J^{kappa zeta}, i.e. the printed
  "xi_T n^kappa t^zeta" must be read with xi_T t -> +xi (the literal substitution
  t = -xi/|xi| flips its sign) AND with the indices of B.28/B.32 transposed (printed n^x t^y in
  J^xy, correct xi^x n^y).
* B.26-B.36 with the projection of Eq. (3.9): App. B drops it (B.3); the kernel applies it,
  which adds +k_T xi_N^{1/2} n^kappa (P xi)^zeta / r + k_T xi_N^{1/2} (xi . n) P^{kappa zeta} / r
  to J^{kappa zeta}_ij (the second term vanishes when xi is perpendicular to n).
* B.30 / B.36: J^{x l}_ij = k_T xi_N^{1/2} n^y and J^{y l}_ij = -k_T xi_N^{1/2} n^x exactly; the
  printed history terms do not exist (f_T depends on l only through the increment u dl).  They
  are the history terms of J^{l x}, J^{l y} with the opposite sign, misplaced.
* B.38 / B.40: J^{l zeta}_ij = -k_T xi_N^{1/2} u^zeta + (k_T/2) xi_N^{-1/2} (u . xi) n^zeta
  (history term missing in print), plus, where xi . n != 0, +k_T xi_N^{1/2} (xi . n) u^zeta / r:
  without the projection it is the term of B.23's first line that B.23 drops by assuming
  f_T . n = 0; with the projection it comes from the rotation of the projection.
* B.48: the history term lacks the factor k_T (and is spurious anyway, see B.30).
* B.53: labelled J_N,ii^{yy}; it is J_N,ii^{y l} = 0.

Guard for vanishing overlap
---------------------------
The history term c_h e0 = k_T e0 / (2 xi_N^{1/2}) is the true derivative of the kernel's force and
diverges as xi_N -> 0 at fixed xi.  Overlaps are resolved only to the round-off of r_ij, so
xi_N is clipped from below at ``xn_floor`` (default ``XN_FLOOR_ULPS * eps * max(L, 1)``, i.e.
64 ulp of the largest coordinate) in that factor only; contacts with xi_N <= 0 (r >= (d_i+d_j)/2)
are not contacts, exactly as in the kernel.  Hence |c_h| <= k_T / (2 xn_floor^{1/2}) and J is
finite for every state the kernel accepts.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .guards import check_no_coincident, check_packing
from .integrate import _check_dt, evaluate_forces
from .model import ContactModel

#: multiple of eps * max(L, 1) below which xi_N is not resolved (guard of the xi_N^{-1/2} terms)
XN_FLOOR_ULPS = 64.0

_D = np.array([-1.0, -1.0, 1.0])


# --------------------------------------------------------------------------------------------
# contact arrays
# --------------------------------------------------------------------------------------------
@dataclass
class ContactArrays:
    """Geometry and forces of the touching pairs, replicating the kernel's arithmetic.

    Attributes (P = number of touching pairs)
    ----------
    i, j : (P,) int64
        Pair indices, i < j; the force f acts on i, -f on j.
    rx, ry, r : (P,)
        Minimum-image separation r_i - r_j and its length [d].
    n, u : (P, 2)
        Normal n = r / r and tangent u = (n^y, -n^x).
    xn : (P,)
        Overlap xi_N = (d_i + d_j)/2 - r > 0 [d].
    k : (P,)
        Lees–Edwards image index (image of j at r_j + k (offset, L)).
    xi : (P, 2)
        Stored history xi_T (zero where the kernel would not use it, i.e. ``touch == 0``) [d].
    e0 : (P, 2)
        Tangential spring vector the kernel uses at dq = 0 (P xi with the projection) [d].
    fn, dfn : (P,)
        f_N(xi_N) and df_N/dxi_N.
    ke, ch : (P,)
        Tangential stiffness k_e and c_h = dk_e/dxi_N (guarded, see module doc).
    f, ft : (P, 2)
        Total elastic force on i from j and its tangential part.
    """

    i: np.ndarray
    j: np.ndarray
    rx: np.ndarray
    ry: np.ndarray
    r: np.ndarray
    n: np.ndarray
    u: np.ndarray
    xn: np.ndarray
    k: np.ndarray
    xi: np.ndarray
    e0: np.ndarray
    fn: np.ndarray
    dfn: np.ndarray
    ke: np.ndarray
    ch: np.ndarray
    f: np.ndarray
    ft: np.ndarray


def _check_model(model):
    if not isinstance(model, ContactModel):
        raise ValueError(f"model must be a ContactModel, got {type(model).__name__}")


def default_xn_floor(packing) -> float:
    """Resolution of xi_N: ``XN_FLOOR_ULPS * eps * max(L, 1)`` [d] (guard of xi_N^{-1/2})."""
    return XN_FLOOR_ULPS * np.finfo(float).eps * max(float(packing.L), 1.0)


def contact_arrays(packing, model: ContactModel, *, xn_floor: float | None = None) -> ContactArrays:
    """Touching pairs of ``packing`` with geometry, forces and stiffnesses (vectorised numpy).

    The minimum image, the contact test ``r^2 < ((d_i + d_j)/2)^2`` and the use of the stored
    history only where ``touch == 1`` follow the force kernel line by line.

    Parameters
    ----------
    packing : Packing
    model : ContactModel
        Coulomb slip (finite ``mu``) is accepted only while no contact slides.
    xn_floor : float, optional
        Lower clip of xi_N in the xi_N^{-1/2} factor [d]; default :func:`default_xn_floor`.
    """
    _check_model(model)
    check_packing(packing)
    packing.ensure_contacts()
    c = packing.contacts
    if xn_floor is None:
        xn_floor = default_xn_floor(packing)
    else:
        xn_floor = float(xn_floor)
        if not (math.isfinite(xn_floor) and xn_floor > 0):
            raise ValueError(f"xn_floor must be finite and > 0, got {xn_floor}")
    q = packing.q
    L = packing.L
    invL = 1.0 / L
    pi, pj = c.pi, c.pj
    rx = q[pi, 0] - q[pj, 0]
    ry = q[pi, 1] - q[pj, 1]
    k = np.floor(ry * invL + 0.5)
    ry = ry - k * L
    rx = rx - k * packing.offset
    rx = rx - L * np.floor(rx * invL + 0.5)
    r2 = rx * rx + ry * ry
    dsum = 0.5 * (packing.diam[pi] + packing.diam[pj])
    m = r2 < dsum * dsum
    i, j = pi[m], pj[m]
    rx, ry, k, dsum = rx[m], ry[m], k[m], dsum[m]
    r = np.sqrt(r2[m])
    check_no_coincident(r, i, j, packing, dsum)
    n = np.stack([rx / r, ry / r], axis=1)
    u = np.stack([n[:, 1], -n[:, 0]], axis=1)
    xn = dsum - r
    sq = np.sqrt(np.maximum(xn, 0.0))
    kn, kt = model.kn, model.kt
    hertz, fric, tang_hertz, proj, slip = model.static_key[:5]
    if hertz:
        fn = kn * xn * sq
        dfn = 1.5 * kn * sq
    else:
        fn = kn * xn
        dfn = np.full_like(xn, kn)
    P = len(i)
    if fric:
        xi = c.xi[m] * c.touch[m].astype(bool)[:, None]
        if proj:
            e0 = xi - np.sum(xi * n, axis=1)[:, None] * n
        else:
            e0 = xi.copy()
        if tang_hertz:
            ke = kt * sq
            ch = 0.5 * kt / np.sqrt(np.maximum(xn, xn_floor))
        else:
            ke = np.full(P, kt)
            ch = np.zeros(P)
        ft = -ke[:, None] * e0
        if slip:
            ftm = np.hypot(ft[:, 0], ft[:, 1])
            if np.any(ftm >= model.mu * fn):
                raise ValueError("the Jacobian of sliding contacts (|f_T| >= mu f_N) is not "
                                 "implemented; use mu = inf (the thesis's model) or a state "
                                 "without sliding contacts")
    else:
        xi = np.zeros((P, 2))
        e0 = np.zeros((P, 2))
        ke = np.zeros(P)
        ch = np.zeros(P)
        ft = np.zeros((P, 2))
    f = fn[:, None] * n + ft
    return ContactArrays(i, j, rx, ry, r, n, u, xn, k, xi, e0, fn, dfn, ke, ch, f, ft)


def contact_matrices(ca: ContactArrays, model: ContactModel, *, increment: bool = True,
                     history: bool = True) -> np.ndarray:
    """3x3 contact matrices K_p = d(f_p, f_T,p . u_p) / d(dr, dl), shape (P, 3, 3).

    Parameters
    ----------
    ca : ContactArrays
    model : ContactModel
    increment : bool
        Include the tangential increment P dr + u dl of the kernel's rule (True for
        derivatives with respect to q; False for the affine step, which keeps xi_T).
    history : bool
        Include the terms linear in xi_T (False gives the matrix at xi_T = 0 with the same
        geometry, used to isolate the history terms).
    """
    n, u, r = ca.n, ca.u, ca.r
    nn = n[:, :, None] * n[:, None, :]
    Pm = np.eye(2)[None] - nn
    K = np.zeros((len(r), 3, 3))
    Krr = -ca.dfn[:, None, None] * nn + (ca.fn / r)[:, None, None] * Pm
    _, fric, _, proj = model.static_key[:4]
    if fric:
        A = np.zeros_like(Pm)
        if increment:
            A += Pm
        e0 = ca.e0 if history else np.zeros_like(ca.e0)
        xi = ca.xi if history else np.zeros_like(ca.xi)
        if proj:
            pxi = e0  # = P xi
            xin = np.sum(xi * n, axis=1)
            A -= (n[:, :, None] * pxi[:, None, :] + xin[:, None, None] * Pm) / r[:, None, None]
        dft = -ca.ke[:, None, None] * A + ca.ch[:, None, None] * e0[:, :, None] * n[:, None, :]
        Krr += dft
        ft = -ca.ke[:, None] * e0
        rtf = np.stack([-ft[:, 1], ft[:, 0]], axis=1)          # R^T f_T
        prtf = np.einsum("pab,pb->pa", Pm, rtf)
        K[:, 2, :2] = np.einsum("pa,pab->pb", u, dft) + prtf / r[:, None]
        if increment:
            K[:, :2, 2] = -ca.ke[:, None] * u
            K[:, 2, 2] = -ca.ke
    K[:, :2, :2] = Krr
    return K


def _assemble(ca: ContactArrays, K: np.ndarray, n: int) -> sp.csr_matrix:
    """Sum the four 3x3 blocks of every contact into a (3n, 3n) CSR matrix (see module doc)."""
    D = _D
    blocks = (-K, -K * D[None, None, :], -D[None, :, None] * K,
              -D[None, :, None] * K * D[None, None, :])
    a = np.arange(3)
    rows, cols, data = [], [], []
    for (bi, bj), B in zip(((ca.i, ca.i), (ca.i, ca.j), (ca.j, ca.i), (ca.j, ca.j)), blocks):
        rows.append((3 * bi[:, None, None] + a[None, :, None]) + 0 * a[None, None, :])
        cols.append((3 * bj[:, None, None] + a[None, None, :]) + 0 * a[None, :, None])
        data.append(B)
    rows = np.concatenate([x.ravel() for x in rows])
    cols = np.concatenate([x.ravel() for x in cols])
    data = np.concatenate([x.ravel() for x in data])
    M = sp.coo_matrix((data, (rows, cols)), shape=(3 * n, 3 * n)).tocsr()
    M.sum_duplicates()
    return M


# --------------------------------------------------------------------------------------------
# public matrices
# --------------------------------------------------------------------------------------------
def jacobian(packing, model: ContactModel, *, history: bool = True,
             xn_floor: float | None = None) -> sp.csr_matrix:
    """Jacobian J = -dF~/dq at the current state (Eq. 3.20; App. B corrected, see module doc).

    Parameters
    ----------
    packing : Packing
        State (usually force-balanced); its tangential history xi_T enters the history terms.
    model : ContactModel
        Normal law hertz/hooke, tangential law hertz/linear, projection on/off; dissipation
        is ignored (q-dot = 0).
    history : bool
        Keep the terms linear in xi_T (default).  False gives J with xi_T set to zero at the
        same geometry.
    xn_floor : float, optional
        Guard of the xi_N^{-1/2} factor [d] (module doc).

    Returns
    -------
    scipy.sparse.csr_matrix, shape (3N, 3N)
        Order [x_0, y_0, l_0, x_1, ...]; units of force / length (k_N d^{1/2} for Hertz,
        k_N for Hooke).
    """
    ca = contact_arrays(packing, model, xn_floor=xn_floor)
    K = contact_matrices(ca, model, increment=True, history=history)
    return _assemble(ca, K, packing.n)


def linear_response_terms(packing, model: ContactModel, *,
                          xn_floor: float | None = None) -> dict:
    """J, b, s and G_A of one state from a single pass over the contacts.

    The same values as :func:`jacobian`, :func:`affine_force_derivative`,
    :func:`stress_gradient` and :func:`affine_stress_derivative` (analytic forms; see those),
    with the contact geometry computed once and the contact matrices K (with and without the
    tangential increment) once each instead of four times: the assembly part of the
    N = 16384 rigidity benchmark.

    Returns
    -------
    dict with ``J`` (csr 3N x 3N), ``b`` (3N,), ``s`` (3N,), ``GA`` (float) [units as above].
    """
    _check_model(model)
    n = packing.n
    ca = contact_arrays(packing, model, xn_floor=xn_floor)
    K = contact_matrices(ca, model, increment=True)
    K0 = contact_matrices(ca, model, increment=False)
    J = _assemble(ca, K, n)
    col = K0[:, :, 0] * ca.ry[:, None]
    b = np.zeros((n, 3))
    np.add.at(b, ca.i, col)
    np.add.at(b, ca.j, col * _D[None, :])
    g = K[:, 0, :] * ca.ry[:, None]
    g[:, 1] += ca.f[:, 0]
    g *= -1.0 / packing.L**2
    sg = np.zeros((n, 3))
    np.add.at(sg, ca.i, g)
    np.add.at(sg, ca.j, g * _D[None, :])
    GA = float(-np.sum(ca.ry**2 * K0[:, 0, 0]) / packing.L**2)
    return {"J": J, "b": b.ravel(), "s": sg.ravel(), "GA": GA}


def history_terms(packing, model: ContactModel, **kw) -> sp.csr_matrix:
    """J - J(xi_T = 0) at the same geometry: the terms linear in xi_T (App. B, last note)."""
    return (jacobian(packing, model, **kw) - jacobian(packing, model, history=False, **kw)).tocsr()


def effective_hessian(packing, model: ContactModel, stiffness: str = "contact") -> sp.csr_matrix:
    """Effective Hessian of App. E, Eq. (E.2), shape (3N, 3N), symmetric.

    U_eff = 1/2 sum_<ij> [ k_N' (dr . n)^2 - (f_N / r) (dr . t)^2 + k_T' dt^2 ],
    dt = dr . t - (dl_i + dl_j), with t = -u (the unit tangent for which dt is, up to sign,
    the tangential increment u . dr + dl of the kernel's rule; with t = +u the coupling of
    rotation and translation would have the wrong sign).

    Parameters
    ----------
    stiffness : {"contact", "literal"}
        ``"literal"``: k_N' = k_N and k_T' = k_T, the constants as printed in Eq. (E.2).
        ``"contact"``: the contact stiffnesses k_N' = df_N/dxi_N ((3/2) k_N xi_N^{1/2} for
        Hertz, k_N for Hooke) and k_T' = k_e (k_T xi_N^{1/2} Hertz-scaled, k_T linear).  With
        xi_T = 0 this equals :func:`jacobian` exactly (SPEC §3).
    """
    if stiffness not in ("contact", "literal"):
        raise ValueError(f"stiffness must be 'contact' or 'literal', got {stiffness!r}")
    ca = contact_arrays(packing, model)
    n, u = ca.n, ca.u
    if stiffness == "contact":
        kN, kT = ca.dfn, ca.ke
    else:
        kN = np.full(len(ca.r), model.kn)
        kT = np.full(len(ca.r), model.kt if model.frictional else 0.0)
    # Hessian of U_eff in z = (dr, dl); J-convention contact matrix is K = -Hz
    g = np.concatenate([u, np.ones((len(ca.r), 1))], axis=1)        # dt = -(g . z)
    Hz = np.zeros((len(ca.r), 3, 3))
    Hz[:, :2, :2] = (kN[:, None, None] * n[:, :, None] * n[:, None, :]
                     - (ca.fn / ca.r)[:, None, None] * u[:, :, None] * u[:, None, :])
    Hz += kT[:, None, None] * g[:, :, None] * g[:, None, :]
    return _assemble(ca, -Hz, packing.n)


def is_symmetric(A, rtol: float = 1e-12) -> bool:
    """True when max|A - A^T| <= rtol * max|A| (dense or sparse; a zero matrix is symmetric)."""
    if sp.issparse(A):
        A = A.tocsr()
        d = abs(A - A.T)
        dmax = d.max() if d.nnz else 0.0
        amax = abs(A).max() if A.nnz else 0.0
    else:
        A = np.asarray(A)
        if A.ndim != 2 or A.shape[0] != A.shape[1]:
            raise ValueError(f"A must be a square matrix, got shape {A.shape}")
        dmax = float(np.max(np.abs(A - A.T))) if A.size else 0.0
        amax = float(np.max(np.abs(A))) if A.size else 0.0
    return bool(dmax <= rtol * amax)


# --------------------------------------------------------------------------------------------
# affine derivatives and stress
# --------------------------------------------------------------------------------------------
def _check_h(h):
    """Finite-difference step: a finite float > 0 (same check as the integrators' dt)."""
    return _check_dt(h, "h")


def _probe(p, model, dq=None, dgamma=0.0):
    """F~ (3N,) and sigma_xy at q + dq (xi_T advanced by the kernel's rule) or after an
    affine step dgamma (xi_T kept); the state of ``p`` is restored."""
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
    return F.ravel(), obs["sigma_xy"]


def affine_force_derivative(packing, model: ContactModel, h: float | None = None) -> np.ndarray:
    """b = dF~/dgamma of the affine step (x_i += dgamma y_i, offset += dgamma L, xi_T kept).

    Analytic (h None): a pair's separation changes by dr = dgamma (r^y, 0), dl = 0, and xi_T is
    not incremented (only re-projected on the new normal), so b collects K(increment=False)
    (r^y, 0, 0) with the same signs as J.  The thesis's |Xi> (Eq. 3.37) is this vector at
    xi_T = 0 up to sign conventions (it keeps J_N only: tangential history terms omitted).

    Parameters
    ----------
    h : float, optional
        If given, central finite difference of the kernel with strain step h instead.

    Returns
    -------
    ndarray (3N,)
        [force] per unit strain, order [x_0, y_0, l_0, ...].  Linear response: J u = b.
    """
    _check_model(model)
    if h is not None:
        h = _check_h(h)
        p = packing.copy()
        p.ensure_contacts()
        Fp, _ = _probe(p, model, dgamma=h)
        Fm, _ = _probe(p, model, dgamma=-h)
        return (Fp - Fm) / (2.0 * h)
    ca = contact_arrays(packing, model)
    K = contact_matrices(ca, model, increment=False)
    col = K[:, :, 0] * ca.ry[:, None]            # d(f, f_T.u)/dgamma per contact
    b = np.zeros((packing.n, 3))
    np.add.at(b, ca.i, col)
    np.add.at(b, ca.j, col * _D[None, :])
    return b.ravel()


def shear_stress(packing, model: ContactModel) -> float:
    """sigma_xy = -(1/L^2) sum_{i<j} f^x_ij r^y_ij (Eq. 3.16) from the contact arrays [force/d]."""
    ca = contact_arrays(packing, model)
    return float(-np.sum(ca.f[:, 0] * ca.ry) / packing.L**2)


def stress_tensor(packing, model: ContactModel) -> np.ndarray:
    """Contact (virial) stress sigma_ab = -(1/L^2) sum_{i<j} f^a_ij r^b_ij, shape (2, 2)
    [force/d]; its xy element is Eq. (3.16).

    f_ij is the contact force on i from j (normal and tangential, at zero velocity) and
    r_ij = r_i - r_j the minimum-image separation.  The sign is that of Eq. (3.16): tension
    positive, so a compressed packing has sigma_xx, sigma_yy < 0.  Static packings only (no
    kinetic term).
    """
    ca = contact_arrays(packing, model)
    f = ca.f
    r = np.stack([ca.rx, ca.ry], axis=1)
    return -(f.T @ r) / packing.L**2


def pressure(packing, model: ContactModel) -> float:
    """Virial pressure P = -(sigma_xx + sigma_yy) / 2 = (1/(2 L^2)) sum_{i<j} f_ij . r_ij
    [force/d], half the trace of :func:`stress_tensor` with the sign that makes P > 0 for a
    compressed packing (the stress of Eq. 3.16 is tension-positive)."""
    s = stress_tensor(packing, model)
    return float(-0.5 * (s[0, 0] + s[1, 1]))


def stress_gradient(packing, model: ContactModel, h: float | None = None) -> np.ndarray:
    """s = d sigma_xy / dq (3N,), with xi_T advanced by the kernel's increment rule.

    d sigma = -(1/L^2) sum_p [r^y df^x + f^x dr^y], df^x = K_p[0] . (dr, dl).  With u the
    non-affine response (J u = b), G = G_A + s . u (see module doc).

    Parameters
    ----------
    h : float, optional
        If given, central finite differences of the kernel's sigma_xy instead (dense loop over
        3N coordinates; for checks).
    """
    _check_model(model)
    n = packing.n
    if h is not None:
        h = _check_h(h)
        p = packing.copy()
        p.ensure_contacts()
        s = np.empty(3 * n)
        for cidx in range(3 * n):
            d = np.zeros((n, 3))
            d.flat[cidx] = h
            _, sp_ = _probe(p, model, dq=d)
            _, sm_ = _probe(p, model, dq=-d)
            s[cidx] = (sp_ - sm_) / (2.0 * h)
        return s
    ca = contact_arrays(packing, model)
    K = contact_matrices(ca, model, increment=True)
    g = K[:, 0, :] * ca.ry[:, None]
    g[:, 1] += ca.f[:, 0]
    g *= -1.0 / packing.L**2
    s = np.zeros((n, 3))
    np.add.at(s, ca.i, g)
    np.add.at(s, ca.j, g * _D[None, :])
    return s.ravel()


def affine_stress_derivative(packing, model: ContactModel, h: float | None = None) -> float:
    """G_A = d sigma_xy / dgamma along the affine step with xi_T kept (Eqs. 3.42, 3.48).

    G_A = -(1/L^2) sum_p (r^y)^2 K_p^{xx}(increment=False).  At xi_T = 0 this is
    (1/L^2) sum_p (r^y)^2 [f_N' (n^x)^2 - (f_N/r) (n^y)^2] > 0 for a compressed packing.
    Sign note: Eq. (3.42) reads (1/2L^2) sum (r^y)^2 J_N,ji^{xx} with J_N of Eq. (3.27)
    (= +df/dq_j, no minus sign); inserting the B.25 element (which follows Eq. 3.20's minus
    sign) instead would flip the sign of G_A.  With xi_T != 0 the history terms of the affine
    step (d k_e/d xi_N and the projection) also enter, which Eq. (3.42) leaves out.

    Parameters
    ----------
    h : float, optional
        If given, central finite difference of the kernel's sigma_xy along the affine step.
    """
    _check_model(model)
    if h is not None:
        h = _check_h(h)
        p = packing.copy()
        p.ensure_contacts()
        _, sp_ = _probe(p, model, dgamma=h)
        _, sm_ = _probe(p, model, dgamma=-h)
        return (sp_ - sm_) / (2.0 * h)
    ca = contact_arrays(packing, model)
    K = contact_matrices(ca, model, increment=False)
    return float(-np.sum(ca.ry**2 * K[:, 0, 0]) / packing.L**2)


# --------------------------------------------------------------------------------------------
# finite differences of the kernel
# --------------------------------------------------------------------------------------------
def jacobian_fd(packing, model: ContactModel, h: float = 1e-7) -> np.ndarray:
    """Dense J = -dF~/dq by central differences of the force kernel (reference, N <~ 128).

    Each coordinate c is displaced by +-h (the exactly representable displacement
    (q_c + h) - q_c is used); ``evaluate_forces`` is called with ``dq`` = that displacement and
    ``update=False``, so xi_T is advanced by the kernel's own increment rule with n at the
    displaced position; velocities are zero (no dissipative forces).

    The differences are only meaningful where no pair opens or closes within +-h: a
    ``RuntimeWarning`` is issued when some candidate pair has |r_ij - (d_i+d_j)/2| < 4 h
    (force-balanced Hertz packings can hold contacts with xi_N ~ (F_Th/k_N)^{2/3} ~ 1e-9).

    Error (derived in tests/test_matrices.py): truncation h^2/6 max|F'''| plus round-off
    ~ eps sum|f|/h per element.

    Returns
    -------
    ndarray (3N, 3N)
    """
    _check_model(model)
    h = _check_h(h)
    p = packing.copy()
    p.ensure_contacts()
    n = p.n
    c = p.contacts
    if len(c.pi):
        rx = p.q[c.pi, 0] - p.q[c.pj, 0]
        ry = p.q[c.pi, 1] - p.q[c.pj, 1]
        k = np.floor(ry / p.L + 0.5)
        ry = ry - k * p.L
        rx = rx - k * p.offset
        rx = rx - p.L * np.floor(rx / p.L + 0.5)
        gap = np.abs(np.hypot(rx, ry) - 0.5 * (p.diam[c.pi] + p.diam[c.pj]))
        if gap.min() < 4 * h:
            import warnings
            warnings.warn(f"a pair is within {gap.min():.1e} d of opening/closing, closer than "
                          f"4 h = {4 * h:.1e}: its finite differences straddle the contact "
                          "switch and are not a derivative", RuntimeWarning, stacklevel=2)
    q0 = p.q.ravel().copy()
    J = np.empty((3 * n, 3 * n))
    for cidx in range(3 * n):
        hp = (q0[cidx] + h) - q0[cidx]
        hm = q0[cidx] - (q0[cidx] - h)
        d = np.zeros((n, 3))
        d.flat[cidx] = hp
        Fp, _ = _probe(p, model, dq=d)
        d.flat[cidx] = -hm
        Fm, _ = _probe(p, model, dq=d)
        J[:, cidx] = -(Fp - Fm) / (hp + hm)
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

    Returns
    -------
    float
        h^2/6 T + 2 R / h.
    """
    ca = contact_arrays(packing, model)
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
