"""Harmonic Hessian (Eq. 4.20, App. H.1) and harmonic Jacobian (App. I.3) as sparse matrices.

Both are 3N x 3N scipy.sparse CSR matrices in the generalized coordinates
q_i = (x_i, y_i, l_i = d_i theta_i / 2) of Eq. (4.1), ordered (x_1, y_1, l_1, x_2, ...), in units
of k_N (a force per length: the Hooke model of Chapter 4 has k_N in force / d).

Per contact (i < j, r = r_i - r_j to the nearest Lees–Edwards image, n = r / |r|,
u = (n^y, -n^x), P = 1 - n n^T, xi_N = (d_i + d_j)/2 - |r|) the force on i depends on the relative
displacement delta r = delta r_i - delta r_j and on delta l = delta l_i + delta l_j.  Writing its
derivatives as

    A = d f / d(delta r)  (2x2),   b = d f / d(delta l)  (2),
    c = d tau / d(delta r) (2),    s = d tau / d(delta l),

with tau = f_T . u = 2 T_ij / d_i (Eq. 3.5), the contact contributes the blocks
J_ii = -[[A, b], [c, s]], J_ij = -[[-A, b], [-c, s]], J_ji = -[[-A, -b], [c, s]],
J_jj = -[[A, -b], [-c, s]] to J = -dF~/dq (Eq. 3.20 / I.1).

* :func:`hessian` — the thesis's Hessian, Eq. (4.19) with the effective pair energy (4.20):
  A = -k' n n^T + (f_N / r) P - k_T P, b = -k_T u, c = -k_T u^T, s = -k_T, where k' = d f_N /
  d xi_N (k_N for Hooke, (3/2) k_N xi_N^{1/2} for Hertz) and the prestress term f_N / r P comes
  from the rotation of the normal force (the ``xi_N / r_ij`` terms of Eqs. H.10–H.21).
  Symmetric by construction, independent of the tangential history.
* :func:`harmonic_jacobian` — the exact derivative of the package's force kernel
  (``forces.force_kernel``) with its tangential-history increment rule, i.e. what a finite
  difference of ``evaluate_forces(..., dq=displacement)`` measures.  It equals the Hessian plus
  the history terms that App. I.2 drops:

  - without the projection of Eq. (4.10): c gains ``f_T^T R P / r`` with R = [[0, 1], [-1, 0]]
    (the rotation of u in the torque f_T . u), which equals ``-k_T (xi_T . n) u^T / r`` — it
    vanishes exactly when xi_T is perpendicular to n, i.e. when Err of Eq. (F.1) is zero.  This is
    the ``(n . f_T) / r`` term of Eq. (I.25) that the thesis sets to zero;
  - with the projection: A gains ``k_T [n (P xi)^T + (xi . n) P] / r`` (the projected spring
    turns with the contact, which changes the normal component of the force) — a
    non-symmetric term of relative size |f_T| / (k_N r) that is *not* round-off.

  ``history=False`` returns the printed App. I.3 form, which is the Hessian.

Sign corrections (decided by finite differences of the kernel, tests/test_hessian.py):
App. I.3 prints J_ij^{x l} = -k_T n^y (I.29), J_ij^{y l} = k_T n^x (I.32), J_ij^{l x} = k_T n^y
(I.33), J_ij^{l y} = -k_T n^x (I.34); the kernel and App. H.1 (H.12, H.14) give
J_ij^{x l} = +k_T n^y, J_ij^{y l} = -k_T n^x, and, from symmetry, J_ij^{l x} = -k_T n^y,
J_ij^{l y} = +k_T n^x (App. H.1 prints only the upper triangle and states H_ij^{alpha beta} =
H_ji^{beta alpha}).  H.17 and H.19/I.37 print the diagonal sums with inconsistent overall signs;
the diagonal block is J_ii = -sum_j (off-diagonal translational block), as in (H.16).
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numba import njit

from .guards import check_no_coincident, check_packing
from .integrate import evaluate_forces
from .model import ContactModel

__all__ = ["pair_geometry", "pair_blocks", "assemble", "hessian", "harmonic_jacobian",
           "jacobian_fd", "affine_blocks"]


def _check_model(model):
    if not isinstance(model, ContactModel):
        raise ValueError(f"model must be a ContactModel, got {type(model).__name__}")
    if model.frictional and model.tangential != "linear":
        raise ValueError("hessian.py covers the linear tangential spring of Eq. (4.9) "
                         f"(tangential='linear') or kt = 0; got tangential={model.tangential!r}")
    if model.frictional and np.isfinite(model.mu):
        raise ValueError("hessian.py assumes no Coulomb slip (mu = inf), got mu = "
                         f"{model.mu}")


def pair_geometry(packing, model: ContactModel | None = None) -> dict:
    """Geometry of the overlapping pairs at the current state (no history update).

    Returns
    -------
    dict with arrays over contacts c (pairs with |r| < (d_i + d_j)/2):
        ``i, j`` (int, i < j), ``rx, ry`` (r_ij = r_i - r_j to the nearest image) [d], ``r`` [d],
        ``nx, ny``, ``xn`` (xi_N) [d], ``xi`` (P, 2) stored tangential history [d] (zero for a
        pair whose touch flag is off), ``k`` (image index in y).
    """
    check_packing(packing)
    packing.ensure_contacts()
    c = packing.contacts
    q = packing.q
    L = packing.L
    rx = q[c.pi, 0] - q[c.pj, 0]
    ry = q[c.pi, 1] - q[c.pj, 1]
    k = np.floor(ry / L + 0.5)
    ry = ry - k * L
    rx = rx - k * packing.offset
    rx = rx - L * np.floor(rx / L + 0.5)
    r = np.sqrt(rx * rx + ry * ry)
    dsum = 0.5 * (packing.diam[c.pi] + packing.diam[c.pj])
    m = r < dsum
    xi = c.xi[m] * (c.touch[m, None] > 0)
    r = r[m]
    check_no_coincident(r, c.pi[m], c.pj[m], packing, dsum[m])
    return dict(i=c.pi[m], j=c.pj[m], rx=rx[m], ry=ry[m], r=r, nx=rx[m] / r, ny=ry[m] / r,
                xn=dsum[m] - r, xi=xi, k=k[m])


def _normal_law(model, xn):
    """(f_N, k' = d f_N / d xi_N) per contact."""
    kn = model.kn
    if model.normal == "hertz":
        sq = np.sqrt(xn)
        return kn * xn * sq, 1.5 * kn * sq
    return kn * xn, np.full_like(xn, kn)


def pair_blocks(packing, model: ContactModel, *, kind: str = "hessian", geom=None):
    """Per-contact derivatives (A, b, c, s) of the pair force f and torque tau = f_T . u.

    Parameters
    ----------
    kind : {"hessian", "jacobian", "affine"}
        "hessian": Eq. (4.20) / App. H.1; "jacobian": exact derivative of the kernel with the
        tangential history advanced by the displacement (App. I.2 plus history terms);
        "affine": derivative with the history *frozen* (the affine step of SPEC §2 leaves xi_T
        unchanged), used for dF~/dgamma.

    Returns
    -------
    geom, A (P,2,2), b (P,2), c (P,2), s (P,)
    """
    _check_model(model)
    if kind not in ("hessian", "jacobian", "affine"):
        raise ValueError(f"kind must be 'hessian', 'jacobian' or 'affine', got {kind!r}")
    g = pair_geometry(packing, model) if geom is None else geom
    nx, ny, r = g["nx"], g["ny"], g["r"]
    m = nx.shape[0]
    n = np.stack([nx, ny], axis=1)
    u = np.stack([ny, -nx], axis=1)
    P = np.eye(2)[None] - n[:, :, None] * n[:, None, :]
    fn, kp = _normal_law(model, g["xn"])
    A = -kp[:, None, None] * n[:, :, None] * n[:, None, :] + (fn / r)[:, None, None] * P
    kt = model.kt if model.frictional else 0.0
    b = np.zeros((m, 2))
    c = np.zeros((m, 2))
    s = np.zeros(m)
    if not model.frictional:
        return g, A, b, c, s
    xi = g["xi"]
    xin = xi[:, 0] * nx + xi[:, 1] * ny
    if model.projection:
        fT = -kt * (xi - xin[:, None] * n)
    else:
        fT = -kt * xi
    if kind == "hessian":
        A = A - kt * P
        b = -kt * u
        c = -kt * u
        s = np.full(m, -kt)
        return g, A, b, c, s
    # rotation of the projection P(n) xi with the contact (projection only)
    if model.projection:
        Pxi = xi - xin[:, None] * n
        AT_rot = kt * (n[:, :, None] * Pxi[:, None, :] + xin[:, None, None] * P) / r[:, None, None]
    else:
        AT_rot = np.zeros((m, 2, 2))
    # torque: d(f_T . u) = u . d f_T + f_T . R P d r / r,  R = [[0, 1], [-1, 0]]
    RtfT = np.stack([-fT[:, 1], fT[:, 0]], axis=1)      # R^T f_T
    c_rot = np.einsum("pa,pab->pb", RtfT, P) / r[:, None]
    if kind == "jacobian":
        AT = -kt * P + AT_rot
        A = A + AT
        b = -kt * u
        c = np.einsum("pa,pab->pb", u, AT) + c_rot
        s = np.full(m, -kt)
    else:  # affine: history frozen, only the geometric rotation terms
        A = A + AT_rot
        c = np.einsum("pa,pab->pb", u, AT_rot) + c_rot
    return g, A, b, c, s


def assemble(n: int, i, j, A, b, c, s, *, index=None, size=None, fmt: str = "csr"):
    """Assemble J = -dF~/dq (3n x 3n CSR) from per-contact derivative blocks (see module doc).

    Parameters
    ----------
    index : ndarray of int (3n,), optional
        Local position of every generalized coordinate in a reduced matrix, -1 to leave it out;
        the result is then ``size x size`` and equals ``J[kept][:, kept]`` (kept = the
        coordinates with index >= 0, in index order) up to the summation order of the
        contact contributions (round-off), without building and slicing the full matrix.
    size : int, optional
        Side of the reduced matrix (default: index.max() + 1).
    fmt : {"csr", "csc"}
        Sparse format of the result.
    """
    if fmt not in ("csr", "csc"):
        raise ValueError(f"fmt must be 'csr' or 'csc', got {fmt!r}")
    if index is None:
        index, size = np.arange(3 * n, dtype=np.int64), 3 * n
    return _assemble_reduced(i, j, A, b, c, s, np.asarray(index, np.int64), size, fmt)


def _assemble_coo(n, i, j, A, b, c, s, fmt="csr"):
    """Reference assembly with numpy COO arrays (the former implementation; tests compare)."""
    m = len(i)
    # block of d(F_i)/d(q_i) per contact: rows (f_x, f_y, tau), cols (dr_x, dr_y, dl)
    blk = np.zeros((m, 3, 3))
    blk[:, :2, :2] = A
    blk[:, :2, 2] = b
    blk[:, 2, :2] = c
    blk[:, 2, 2] = s
    sgn_ii = np.array([[1, 1, 1], [1, 1, 1], [1, 1, 1]], float)
    sgn_ij = np.array([[-1, -1, 1], [-1, -1, 1], [-1, -1, 1]], float)
    sgn_ji = np.array([[-1, -1, -1], [-1, -1, -1], [1, 1, 1]], float)
    sgn_jj = np.array([[1, 1, -1], [1, 1, -1], [-1, -1, 1]], float)
    rows, cols, vals = [], [], []
    a3 = np.arange(3)
    for (ri, ci, sg) in ((i, i, sgn_ii), (i, j, sgn_ij), (j, i, sgn_ji), (j, j, sgn_jj)):
        R = (3 * ri)[:, None, None] + a3[None, :, None] + 0 * a3[None, None, :]
        C = (3 * ci)[:, None, None] + 0 * a3[None, :, None] + a3[None, None, :]
        rows.append(R.ravel())
        cols.append(C.ravel())
        vals.append((-sg[None] * blk).ravel())
    M = sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(3 * n, 3 * n))
    M = M.tocsr()
    M.sum_duplicates()
    return M if fmt == "csr" else M.tocsc()


_SIGNS = (np.ones((3, 3)),                                             # J_ii
          np.array([[-1, -1, 1], [-1, -1, 1], [-1, -1, 1]], float),   # J_ij
          np.array([[-1, -1, -1], [-1, -1, -1], [1, 1, 1]], float),   # J_ji
          np.array([[1, 1, -1], [1, 1, -1], [-1, -1, 1]], float))     # J_jj


_SIGN_ARRAY = np.stack(_SIGNS)


@njit(cache=True)
def _coo_entries(i, j, blk, index, signs):
    """COO triplets of the contact blocks (module doc) on the coordinates with index >= 0."""
    m = i.shape[0]
    rows = np.empty(36 * m, np.int64)
    cols = np.empty(36 * m, np.int64)
    vals = np.empty(36 * m)
    cnt = 0
    for q in range(4):                      # ii, ij, ji, jj
        for c in range(m):
            ri = i[c] if q < 2 else j[c]
            ci = i[c] if q == 0 or q == 2 else j[c]
            for a in range(3):
                r = index[3 * ri + a]
                if r < 0:
                    continue
                for bb in range(3):
                    cc = index[3 * ci + bb]
                    if cc < 0:
                        continue
                    rows[cnt] = r
                    cols[cnt] = cc
                    vals[cnt] = -signs[q, a, bb] * blk[c, a, bb]
                    cnt += 1
    return rows[:cnt], cols[:cnt], vals[:cnt]


def _assemble_reduced(i, j, A, b, c, s, index, size, fmt):
    m = len(i)
    blk = np.empty((m, 3, 3))
    blk[:, :2, :2] = A
    blk[:, :2, 2] = b
    blk[:, 2, :2] = c
    blk[:, 2, 2] = s
    r, cc, v = _coo_entries(np.asarray(i, np.int64), np.asarray(j, np.int64), blk, index,
                            _SIGN_ARRAY)
    if size is None:
        size = int(index.max()) + 1 if index.size else 0
    cls = sp.csr_matrix if fmt == "csr" else sp.csc_matrix
    return cls((v, (r, cc)), shape=(size, size))


def hessian(packing, model: ContactModel) -> sp.csr_matrix:
    """Hessian of Eq. (4.19)–(4.20), explicit elements App. H.1 (H.10–H.21) [k_N].

    Parameters
    ----------
    packing : Packing
        State (usually at force balance).  Lees–Edwards images enter through r_ij only
        (App. H.2), so H is symmetric at any strain.
    model : ContactModel
        Normal law "hooke" (Eq. 4.8) or "hertz" (then k' = (3/2) k_N xi_N^{1/2}); tangential
        spring "linear" (Eq. 4.9) or kt = 0.  For kt = 0 the l-rows and columns are zero.

    Returns
    -------
    scipy.sparse.csr_matrix, shape (3N, 3N), symmetric.
    """
    g, A, b, c, s = pair_blocks(packing, model, kind="hessian")
    return assemble(packing.n, g["i"], g["j"], A, b, c, s)


def harmonic_jacobian(packing, model: ContactModel, *, history: bool = True) -> sp.csr_matrix:
    """Jacobian J = -dF~/dq of the force kernel (Eq. 3.20, App. I.1–I.3) [k_N].

    Parameters
    ----------
    history : bool
        True (default): the exact derivative of ``evaluate_forces`` with the kernel's
        tangential-history increment rule (projection as in ``model``), including the terms
        App. I.2 drops (see module docstring).  False: the printed App. I.3 form with corrected
        signs, which equals :func:`hessian`.

    Returns
    -------
    scipy.sparse.csr_matrix, shape (3N, 3N); non-symmetric in general.
    """
    g, A, b, c, s = pair_blocks(packing, model, kind="jacobian" if history else "hessian")
    return assemble(packing.n, g["i"], g["j"], A, b, c, s)


def affine_blocks(packing, model: ContactModel, geom=None):
    """Per-contact derivatives with the tangential history frozen (affine step, SPEC §2)."""
    return pair_blocks(packing, model, kind="affine", geom=geom)


def jacobian_fd(packing, model: ContactModel, h: float = 1e-6, dofs=None) -> np.ndarray:
    """Central finite-difference Jacobian -dF~/dq of the force kernel (dense, 3N x len(dofs)).

    Each column displaces one generalized coordinate by +-h and evaluates
    ``evaluate_forces(p, model, dq=displacement, update=False)`` so that xi_T is advanced by the
    kernel's own increment rule (and the stored state is left untouched).

    Parameters
    ----------
    h : float
        Displacement [d], in (0, 1e-2].  Truncation error O(h^2), round-off O(eps |F| / h).
    dofs : sequence of int, optional
        Flat indices 3 i + alpha of the columns to compute (default: all 3N).
    """
    h = float(h)
    if not (0 < h <= 1e-2):
        raise ValueError(f"h must lie in (0, 1e-2], got {h}")
    _check_model(model)
    n = packing.n
    dofs = range(3 * n) if dofs is None else list(dofs)
    packing.ensure_contacts()
    v0 = np.zeros((n, 3))
    out = np.empty((3 * n, len(dofs)))
    for col, d in enumerate(dofs):
        if not (0 <= d < 3 * n):
            raise ValueError(f"dofs must lie in [0, {3 * n}), got {d}")
        Fs = []
        for sgn in (1.0, -1.0):
            p = packing.copy()
            dq = np.zeros((n, 3))
            dq.flat[d] = sgn * h
            p.q += dq
            F, _ = evaluate_forces(p, model, v=v0, dq=dq, update=False)
            Fs.append(F.ravel())
        out[:, col] = -(Fs[0] - Fs[1]) / (2 * h)
    return out
