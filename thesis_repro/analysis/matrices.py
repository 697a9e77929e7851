"""Jacobian, Hessian, effective Hessian, affine derivatives and stress gradients of one state,
for every contact law of the package (Hertz and Hooke normal, Hertz-scaled and linear tangential
springs, projection on or off; Sec. 3.3, 4.3, App. A, B, E, H, I).

One contact-geometry pass (:func:`thesis_repro.analysis.contacts.contact_geometry`), one 3x3 contact
matrix per pair (:func:`contact_matrices`, ``kind`` = "jacobian" | "hessian" | "affine" |
"normal") and one assembly (:func:`assemble`) give every matrix and vector here.  Everything is
derived from the force law of :mod:`thesis_repro.kernel.forces` itself (the kernel is the definition of
the model) and checked against central differences of that kernel (:mod:`thesis_repro.analysis.fd`,
tests/test_matrices.py, tests/test_hessian.py).  The thesis's formulas as printed live in
:mod:`thesis_repro.analysis.printed`.

Matrices (3N x 3N, CSR, units of force / length: k_N d^{1/2} for Hertz, k_N for Hooke)
--------
* :func:`jacobian` — J = -dF~/dq of the kernel with its tangential-history increment rule
  (Eq. 3.20; App. B and App. I.2 corrected, history terms included).
* :func:`backbone_jacobian` — J of the backbone, the rattlers removed with their contacts
  (App. D.1).
* :func:`hessian` — the Hessian of Eq. (4.19)-(4.20) (App. H.1): the contact matrices at
  xi_T = 0 with the same geometry, k' = df_N/dxi_N and k_e the tangential stiffness
  (k_T linear, k_T xi_N^{1/2} Hertz-scaled), symmetric; equal to ``jacobian(history=False)``
  and to the App. E effective Hessian with the contact stiffnesses.  The history terms
  J - H are the ones App. I.2 drops (the ``(n . f_T) / r`` term of Eq. I.25 and, with the
  projection, the rotation of the projected spring).
* :func:`effective_hessian` — App. E, Eq. (E.2).

Sign corrections of App. I.3 (decided by finite differences of the kernel, tests/test_hessian.py):
App. I.3 prints J_ij^{x l} = -k_T n^y (I.29), J_ij^{y l} = k_T n^x (I.32), J_ij^{l x} = k_T n^y
(I.33), J_ij^{l y} = -k_T n^x (I.34); the kernel and App. H.1 (H.12, H.14) give
J_ij^{x l} = +k_T n^y, J_ij^{y l} = -k_T n^x, J_ij^{l x} = -k_T n^y, J_ij^{l y} = +k_T n^x.
H.17 and H.19/I.37 print the diagonal sums with inconsistent overall signs; the diagonal block
is J_ii = -sum_j (off-diagonal translational block), as in (H.16).

Stresses: ``stress="xy"`` is sigma_xy of Eq. (3.16) (Ch. 3), ``stress="sym"`` the symmetrised
shear stress of Eq. (4.15) / (J.1) (Ch. 4), both -(1/L^2) sums over contacts [force/d].
Printed-formula notes of Ch. 4: Eq. (4.43) prints H_N^{yy} in the second term where the
derivation (J.11) gives H^{yx}; (J.9) drops the terms f_ij^y (affine change of r^x) = f^y r^y,
which do not vanish at force balance (they are -L^2 sigma_yy).  :func:`affine_rigidity` keeps
them (the exact affine derivative).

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
  ``G_A`` = :func:`affine_rigidity`.  (Sign check: after the affine step the force is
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
the ``P dr`` part of A (``kind="affine"`` of :func:`contact_matrices`).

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

"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numba import njit

from thesis_repro.analysis.contacts import ContactGeometry, contact_geometry, default_xn_floor  # noqa: F401
from thesis_repro.kernel.model import ContactModel

_D = np.array([-1.0, -1.0, 1.0])

#: the four contact matrix kinds of :func:`contact_matrices`
KINDS = ("jacobian", "hessian", "affine", "normal")
#: the two stresses: sigma_xy of Eq. (3.16) and the symmetrised stress of Eq. (4.15)
STRESSES = ("xy", "sym")
#: the two matrices of the linear response: the kernel Jacobian and the Hessian of Eq. (4.20)
MATRICES = ("jacobian", "hessian")

__all__ = ["ContactGeometry", "contact_geometry", "contact_matrices", "assemble", "jacobian",
           "backbone_jacobian", "hessian", "history_terms", "effective_hessian", "is_symmetric",
           "affine_force_derivative", "stress_gradient", "affine_rigidity", "shear_stress",
           "stress_tensor", "pressure", "LinearTerms", "linear_response_terms", "KINDS",
           "STRESSES", "MATRICES"]


def _check_model(model):
    if not isinstance(model, ContactModel):
        raise ValueError(f"model must be a ContactModel, got {type(model).__name__}")


def _check_choice(name, value, allowed):
    if value not in allowed:
        raise ValueError(f"{name} must be one of {allowed}, got {value!r}")


# --------------------------------------------------------------------------------------------
# contact matrices and the one assembly
# --------------------------------------------------------------------------------------------
def contact_matrices(cg: ContactGeometry, model: ContactModel, kind: str = "jacobian"
                     ) -> np.ndarray:
    """3x3 contact matrices K_p = d(f_p, f_T,p . u_p) / d(dr, dl), shape (P, 3, 3) [force/d].

    Parameters
    ----------
    cg : ContactGeometry
    model : ContactModel
    kind : {"jacobian", "hessian", "affine", "normal"}
        "jacobian": the kernel's derivative for a displacement, with the tangential increment
        P dr + u dl and the history terms (Eq. 3.20, module doc).  "hessian": the same at
        xi_T = 0 with the same geometry (Eq. 4.20; App. H.1).  "affine": the affine step of
        SPEC §2, which keeps xi_T (no increment, history terms kept) — b and G_A of the
        kernel.  "normal": the normal force alone, -f_N' n n^T + (f_N / r) P (the J_N / H_N of
        Eqs. 3.27, 4.38, whose affine part is the thesis's |Xi>).

    Returns
    -------
    ndarray, shape (P, 3, 3)
        K_p in the variables (dr^x, dr^y, dl) of pair p [force/d]: k_N d^{1/2} for Hertz,
        k_N for Hooke.
    """
    _check_choice("kind", kind, KINDS)
    n, u, r = cg.n, cg.u, cg.r
    nn = n[:, :, None] * n[:, None, :]
    Pm = np.eye(2)[None] - nn
    K = np.zeros((len(r), 3, 3))
    Krr = -cg.dfn[:, None, None] * nn + (cg.fn / r)[:, None, None] * Pm
    _, fric, _, proj = model.static_key[:4]
    increment = kind in ("jacobian", "hessian")
    history = kind in ("jacobian", "affine")
    if fric and kind != "normal":
        A = np.zeros_like(Pm)
        if increment:
            A += Pm
        e0 = cg.e0 if history else np.zeros_like(cg.e0)
        xi = cg.xi if history else np.zeros_like(cg.xi)
        if proj:
            pxi = e0  # = P xi
            xin = np.sum(xi * n, axis=1)
            A -= (n[:, :, None] * pxi[:, None, :] + xin[:, None, None] * Pm) / r[:, None, None]
        dft = -cg.ke[:, None, None] * A + cg.ch[:, None, None] * e0[:, :, None] * n[:, None, :]
        Krr += dft
        ft = -cg.ke[:, None] * e0
        rtf = np.stack([-ft[:, 1], ft[:, 0]], axis=1)          # R^T f_T
        prtf = np.einsum("pab,pb->pa", Pm, rtf)
        K[:, 2, :2] = np.einsum("pa,pab->pb", u, dft) + prtf / r[:, None]
        if increment:
            K[:, :2, 2] = -cg.ke[:, None] * u
            K[:, 2, 2] = -cg.ke
    K[:, :2, :2] = Krr
    return K


_SIGNS = np.stack((np.ones((3, 3)),                      # J_ii = -K
                   np.ones((3, 1)) * _D[None, :],        # J_ij = -K D
                   _D[:, None] * np.ones((1, 3)),        # J_ji = -D K
                   _D[:, None] * _D[None, :]))           # J_jj = -D K D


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


def assemble(cg: ContactGeometry, K: np.ndarray, n: int, *, index=None, size=None,
             fmt: str = "csr"):
    """Sum the four 3x3 blocks of every contact into J = -dF~/dq (module doc) [units of K].

    J_ii += -K, J_ij += -K D, J_ji += -D K, J_jj += -D K D with D = diag(-1, -1, +1).

    Parameters
    ----------
    cg : ContactGeometry
        Supplies the pair indices ``i``, ``j``.
    K : (P, 3, 3) ndarray
        Contact matrices (:func:`contact_matrices`).
    n : int
        Number of grains N.
    index : ndarray of int (3N,), optional
        Local position of every generalized coordinate in a reduced matrix, -1 to leave it out;
        the result is then ``size x size`` and equals ``J[kept][:, kept]`` (kept = the
        coordinates with index >= 0, in index order), without building the full matrix.
    size : int, optional
        Side of the reduced matrix (default: index.max() + 1).
    fmt : {"csr", "csc"}
        Sparse format of the result.

    Returns
    -------
    scipy.sparse matrix, (3N, 3N) or (size, size)
    """
    _check_choice("fmt", fmt, ("csr", "csc"))
    if index is None:
        index, size = np.arange(3 * n, dtype=np.int64), 3 * n
    index = np.asarray(index, np.int64)
    r, c, v = _coo_entries(np.asarray(cg.i, np.int64), np.asarray(cg.j, np.int64),
                           np.ascontiguousarray(K, dtype=np.float64), index, _SIGNS)
    if size is None:
        size = int(index.max()) + 1 if index.size else 0
    M = sp.coo_matrix((v, (r, c)), shape=(size, size)).tocsr()
    M.sum_duplicates()
    return M if fmt == "csr" else M.tocsc()


# --------------------------------------------------------------------------------------------
# matrices
# --------------------------------------------------------------------------------------------
def jacobian(packing, model: ContactModel, *, history: bool = True,
             xn_floor: float | None = None, geometry: ContactGeometry | None = None
             ) -> sp.csr_matrix:
    """Jacobian J = -dF~/dq at the current state (Eq. 3.20; App. B, I corrected, module doc).

    Parameters
    ----------
    packing : Packing
        State (usually force-balanced); its tangential history xi_T enters the history terms.
    model : ContactModel
        Normal law hertz/hooke, tangential law hertz/linear, projection on/off; dissipation
        is ignored (q-dot = 0).
    history : bool
        Keep the terms linear in xi_T (default).  False gives J with xi_T set to zero at the
        same geometry, i.e. the Hessian of Eq. (4.20) (:func:`hessian`).
    xn_floor : float, optional
        Guard of the xi_N^{-1/2} factor [d] (:mod:`thesis_repro.analysis.contacts`).
    geometry : ContactGeometry, optional
        :func:`contact_geometry` of this state and model, if the caller has it.

    Returns
    -------
    scipy.sparse.csr_matrix, shape (3N, 3N)
        Order [x_0, y_0, l_0, x_1, ...]; units of force / length (k_N d^{1/2} for Hertz,
        k_N for Hooke).
    """
    _check_model(model)
    cg = contact_geometry(packing, model, xn_floor=xn_floor) if geometry is None else geometry
    K = contact_matrices(cg, model, "jacobian" if history else "hessian")
    return assemble(cg, K, packing.n)


def backbone_jacobian(packing, model: ContactModel, rattler, *, history: bool = True,
                      geometry: ContactGeometry | None = None) -> sp.csr_matrix:
    """Jacobian of the backbone: the rattler grains removed together with their contacts
    (App. D.1 removes the rattler grains, Fig. D.1) [force/d].

    Deleting only the rattlers' rows and columns of :func:`jacobian` would keep the stiffness
    of every rattler-backbone contact on the backbone grain's diagonal block, as if the
    rattler were pinned; the two global translations would then no longer be zero modes of
    the backbone.  Here those contacts are left out of the assembly, so J_b e_x = J_b e_y = 0
    (App. A) holds on the backbone exactly.

    Parameters
    ----------
    packing : Packing
        State.
    model : ContactModel
        Contact law.
    rattler : (N,) bool ndarray
        Rattler mask (:func:`thesis_repro.analysis.rattlers.find_rattlers`).
    history : bool
        As in :func:`jacobian` (False: the Hessian of Eq. 4.20).
    geometry : ContactGeometry, optional
        :func:`contact_geometry` of this state and model.

    Returns
    -------
    scipy.sparse.csr_matrix, shape (3N, 3N)
        The rattlers' rows and columns are zero; take the backbone's coordinates with
        ``RattlerResult.dof_mask()``.  Units as :func:`jacobian`.
    """
    _check_model(model)
    rattler = np.asarray(rattler, bool)
    if rattler.shape != (packing.n,):
        raise ValueError(f"rattler must be a bool array of shape ({packing.n},), "
                         f"got shape {rattler.shape}")
    cg = contact_geometry(packing, model) if geometry is None else geometry
    cg = cg.subset(~rattler[cg.i] & ~rattler[cg.j])
    K = contact_matrices(cg, model, "jacobian" if history else "hessian")
    return assemble(cg, K, packing.n)


def hessian(packing, model: ContactModel, *, geometry: ContactGeometry | None = None
            ) -> sp.csr_matrix:
    """Hessian of Eq. (4.19)-(4.20), explicit elements App. H.1 (H.10-H.21) [force/d].

    A = -k' n n^T + (f_N / r) P - k_e P, b = -k_e u, c = -k_e u^T, s = -k_e per contact (the
    f_N / r P term is the rotation of the normal force, the ``xi_N / r_ij`` terms of
    Eqs. H.10-H.21), with k' = df_N/dxi_N (k_N Hooke, (3/2) k_N xi_N^{1/2} Hertz) and k_e the
    tangential stiffness (k_T linear, k_T xi_N^{1/2} Hertz-scaled).  Independent of the
    tangential history; the Lees–Edwards images enter through r_ij only (App. H.2), so H is
    symmetric at any strain.  For k_T = 0 the l-rows and columns are zero.

    Parameters
    ----------
    packing : Packing
    model : ContactModel
        Any contact law of the package (Hertz or Hooke normal, Hertz-scaled or linear
        tangential).
    geometry : ContactGeometry, optional
        :func:`contact_geometry` of this state and model.

    Returns
    -------
    scipy.sparse.csr_matrix, shape (3N, 3N)
        Symmetric; units of force / length [force/d] (k_N d^{1/2} Hertz, k_N Hooke).
    """
    return jacobian(packing, model, history=False, geometry=geometry)


def history_terms(packing, model: ContactModel, **kw) -> sp.csr_matrix:
    """J - H at the same geometry: the terms linear in xi_T (App. B last note, App. I.2)
    [force/d].

    Parameters
    ----------
    packing : Packing
        State (usually force-balanced); positions in [d], its tangential history xi_T
        enters the history terms.
    model : ContactModel
        Contact law (normal hertz/hooke, tangential hertz/linear, projection on/off).
    **kw
        Keyword arguments of :func:`jacobian` (``xn_floor``, ``geometry``).

    Returns
    -------
    scipy.sparse.csr_matrix, shape (3N, 3N)
        J - H (Eq. 3.20 minus Eq. 4.20) [force/d]; zero when xi_T = 0.
    """
    return (jacobian(packing, model, **kw) - jacobian(packing, model, history=False, **kw)).tocsr()


def effective_hessian(packing, model: ContactModel, stiffness: str = "contact") -> sp.csr_matrix:
    """Effective Hessian of App. E, Eq. (E.2), shape (3N, 3N), symmetric [force/d].

    U_eff = 1/2 sum_<ij> [ k_N' (dr . n)^2 - (f_N / r) (dr . t)^2 + k_T' dt^2 ],
    dt = dr . t - (dl_i + dl_j), with t = -u (the unit tangent for which dt is, up to sign,
    the tangential increment u . dr + dl of the kernel's rule; with t = +u the coupling of
    rotation and translation would have the wrong sign).

    Parameters
    ----------
    packing : Packing
        State (usually force-balanced); positions in [d], its tangential history xi_T
        enters the history terms.
    model : ContactModel
        Contact law (normal hertz/hooke, tangential hertz/linear, projection on/off).
    stiffness : {"contact", "literal"}
        ``"literal"``: k_N' = k_N and k_T' = k_T, the constants as printed in Eq. (E.2).
        ``"contact"``: the contact stiffnesses k_N' = df_N/dxi_N ((3/2) k_N xi_N^{1/2} for
        Hertz, k_N for Hooke) and k_T' = k_e (k_T xi_N^{1/2} Hertz-scaled, k_T linear).  Then
        this is :func:`hessian` (Eq. 4.20) to round-off, and equals :func:`jacobian` at
        xi_T = 0 (SPEC §3).

    Returns
    -------
    scipy.sparse.csr_matrix, shape (3N, 3N)
        The Hessian of U_eff (Eq. E.2), symmetric [force/d].
    """
    if stiffness not in ("contact", "literal"):
        raise ValueError(f"stiffness must be 'contact' or 'literal', got {stiffness!r}")
    ca = contact_geometry(packing, model)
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
    return assemble(ca, -Hz, packing.n)


def is_symmetric(A, rtol: float = 1e-12) -> bool:
    """True when max|A - A^T| <= rtol * max|A| (dense or sparse; a zero matrix is symmetric).

    Parameters
    ----------
    A : ndarray or scipy.sparse matrix, square
        The matrix (any units).
    rtol : float
        Tolerance relative to max|A| [dimensionless].

    Returns
    -------
    bool
        Whether A is symmetric to ``rtol``.

    Raises
    ------
    ValueError
        If a dense ``A`` is not square.
    """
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
# affine derivatives and stress (shared by the separate functions and the one-pass terms)
# --------------------------------------------------------------------------------------------
def _scatter(cg, g, n):
    """sum over contacts of g on i and g D on j, (3N,)."""
    out = np.zeros((n, 3))
    np.add.at(out, cg.i, g)
    np.add.at(out, cg.j, g * _D[None, :])
    return out.ravel()


def _b(cg, K0, n):
    return _scatter(cg, K0[:, :, 0] * cg.ry[:, None], n)


def _s(cg, K, n, L, stress):
    if stress == "xy":
        g = K[:, 0, :] * cg.ry[:, None]
        g[:, 1] += cg.f[:, 0]
        g *= -1.0 / L**2
    else:
        g = K[:, 0, :] * cg.ry[:, None] + K[:, 1, :] * cg.rx[:, None]
        g[:, 0] += cg.f[:, 1]
        g[:, 1] += cg.f[:, 0]
        g = -g / (2 * L**2)
    return _scatter(cg, g, n)


def _ga(cg, K0, L, stress):
    if stress == "xy":
        return float(-np.sum(cg.ry**2 * K0[:, 0, 0]) / L**2)
    dfx, dfy = K0[:, 0, 0] * cg.ry, K0[:, 1, 0] * cg.ry
    return float(-np.sum(dfx * cg.ry + dfy * cg.rx + cg.f[:, 1] * cg.ry) / (2 * L**2))


def _kinds(matrix):
    """(kind of the matrix and of the stress gradient, kind of the affine step)."""
    _check_choice("matrix", matrix, MATRICES)
    # Eq. (4.38): with the Hessian only the normal part H_N enters |Xi>
    return ("jacobian", "affine") if matrix == "jacobian" else ("hessian", "normal")


def affine_force_derivative(packing, model: ContactModel, *, matrix: str = "jacobian",
                            geometry: ContactGeometry | None = None) -> np.ndarray:
    """b = dF~/dgamma of the affine step (x_i += dgamma y_i, offset += dgamma L, xi_T kept).

    A pair's separation changes by dr = dgamma (r^y, 0), dl = 0, and xi_T is not incremented
    (only re-projected on the new normal), so b collects K(kind="affine") (r^y, 0, 0) with the
    same signs as J.  Linear response: J u = b (Eq. 3.33 as force balance after the step).

    Parameters
    ----------
    packing : Packing
        State (usually force-balanced); positions in [d], its tangential history xi_T
        enters the history terms.
    model : ContactModel
        Contact law (normal hertz/hooke, tangential hertz/linear, projection on/off).
    matrix : {"jacobian", "hessian"}
        "jacobian": the exact derivative of the kernel (history terms included).  "hessian":
        the thesis's -|Xi> of Eq. (4.38) (normal part H_N only: "H_T does not affect |Xi>"),
        equal to the Xi of Eq. (3.37) at xi_T = 0 up to its sign convention.
    geometry : ContactGeometry, optional

    Returns
    -------
    ndarray (3N,)
        [force] per unit strain, order [x_0, y_0, l_0, ...].
    """
    _check_model(model)
    _, kaff = _kinds(matrix)
    cg = contact_geometry(packing, model) if geometry is None else geometry
    return _b(cg, contact_matrices(cg, model, kaff), packing.n)


def stress_gradient(packing, model: ContactModel, *, stress: str = "xy",
                    matrix: str = "jacobian", geometry: ContactGeometry | None = None
                    ) -> np.ndarray:
    """s = d sigma / dq (3N,) for a displacement that advances xi_T [force/d^2].

    d sigma_xy = -(1/L^2) sum_p [r^y df^x + f^x dr^y] (Eq. 3.16) or d sigma_sym =
    -(1/2L^2) sum_p [r^y df^x + f^x dr^y + r^x df^y + f^y dr^x] (Eq. 4.15), with
    df = K_p[:2] . (dr, dl).  With u the non-affine response (M u = b),
    G = G_A + s . u (Eq. 3.41 / 4.47).

    Parameters
    ----------
    packing : Packing
        State (usually force-balanced); positions in [d], its tangential history xi_T
        enters the history terms.
    model : ContactModel
        Contact law (normal hertz/hooke, tangential hertz/linear, projection on/off).
    stress : {"xy", "sym"}
        sigma_xy of Eq. (3.16) or the symmetrised stress of Eq. (4.15).
    matrix : {"jacobian", "hessian"}
        Contact matrices of the kernel Jacobian or of the Hessian of Eq. (4.20) (the thesis's
        <Theta| of Eq. 4.48 up to the factor -L^2).
    geometry : ContactGeometry, optional

    Returns
    -------
    ndarray (3N,)
        d sigma / dq [force/d^2], order [x_0, y_0, l_0, ...].
    """
    _check_model(model)
    _check_choice("stress", stress, STRESSES)
    kmat, _ = _kinds(matrix)
    cg = contact_geometry(packing, model) if geometry is None else geometry
    return _s(cg, contact_matrices(cg, model, kmat), packing.n, packing.L, stress)


def affine_rigidity(packing, model: ContactModel, *, stress: str = "xy",
                    matrix: str = "jacobian", geometry: ContactGeometry | None = None) -> float:
    """G_A = d sigma / d gamma along the affine step with xi_T kept (Eqs. 3.42, 3.48, 4.43,
    4.49) [force/d].

    xy: G_A = -(1/L^2) sum_p (r^y)^2 K_p^{xx}(affine); at xi_T = 0 this is
    (1/L^2) sum_p (r^y)^2 [f_N' (n^x)^2 - (f_N/r) (n^y)^2] > 0 for a compressed packing.
    Sign note: Eq. (3.42) reads (1/2L^2) sum (r^y)^2 J_N,ji^{xx} with J_N of Eq. (3.27)
    (= +df/dq_j, no minus sign); inserting the B.25 element (which follows Eq. 3.20's minus
    sign) instead would flip the sign of G_A.  With xi_T != 0 the history terms of the affine
    step (d k_e/d xi_N and the projection) also enter, which Eq. (3.42) leaves out.
    sym: d(f^x r^y + f^y r^x) = df . (r^y, r^x) + f^y d r^x with d r^x / d gamma = r^y (the
    f^y r^y term that Eq. J.9 drops is kept).

    Parameters
    ----------
    packing : Packing
        State (usually force-balanced); positions in [d], its tangential history xi_T
        enters the history terms.
    model : ContactModel
        Contact law (normal hertz/hooke, tangential hertz/linear, projection on/off).
    stress : {"xy", "sym"}
        sigma_xy of Eq. (3.16) or the symmetrised stress of Eq. (4.15).
    matrix : {"jacobian", "hessian"}
        "hessian": the affine force of the normal part only (Eq. 4.38), as in Ch. 4.
    geometry : ContactGeometry, optional

    Returns
    -------
    float
        G_A [force/d] (rigidity unit G* = k_N d^{1/2} for Hertz, k_N for Hooke; SPEC §1).
    """
    _check_model(model)
    _check_choice("stress", stress, STRESSES)
    _, kaff = _kinds(matrix)
    cg = contact_geometry(packing, model) if geometry is None else geometry
    return _ga(cg, contact_matrices(cg, model, kaff), packing.L, stress)


def shear_stress(packing, model: ContactModel, stress: str = "xy") -> float:
    """Shear stress from the contact geometry [force/d]: sigma_xy = -(1/L^2) sum_{i<j}
    f^x_ij r^y_ij (Eq. 3.16, ``stress="xy"``) or the symmetrised
    -(1/2L^2) sum (f^x r^y + f^y r^x) (Eq. 4.15, ``stress="sym"``).

    Parameters
    ----------
    packing : Packing
        State (usually force-balanced); positions in [d], its tangential history xi_T
        enters the history terms.
    model : ContactModel
        Contact law (normal hertz/hooke, tangential hertz/linear, projection on/off).
    stress : {"xy", "sym"}
        sigma_xy of Eq. (3.16) or the symmetrised stress of Eq. (4.15).

    Returns
    -------
    float
        The shear stress [force/d] (tension positive).
    """
    _check_choice("stress", stress, STRESSES)
    ca = contact_geometry(packing, model)
    if stress == "xy":
        return float(-np.sum(ca.f[:, 0] * ca.ry) / packing.L**2)
    return float(-np.sum(ca.f[:, 0] * ca.ry + ca.f[:, 1] * ca.rx) / (2 * packing.L**2))


def stress_tensor(packing, model: ContactModel) -> np.ndarray:
    """Contact (virial) stress sigma_ab = -(1/L^2) sum_{i<j} f^a_ij r^b_ij, shape (2, 2)
    [force/d]; its xy element is Eq. (3.16).

    f_ij is the contact force on i from j (normal and tangential, at zero velocity) and
    r_ij = r_i - r_j the minimum-image separation.  The sign is that of Eq. (3.16): tension
    positive, so a compressed packing has sigma_xx, sigma_yy < 0.  Static packings only (no
    kinetic term).

    Parameters
    ----------
    packing : Packing
        State (usually force-balanced); positions in [d], its tangential history xi_T
        enters the history terms.
    model : ContactModel
        Contact law (normal hertz/hooke, tangential hertz/linear, projection on/off).

    Returns
    -------
    ndarray, shape (2, 2)
        sigma_ab [force/d], a the force component, b the separation component.
    """
    ca = contact_geometry(packing, model)
    f = ca.f
    r = np.stack([ca.rx, ca.ry], axis=1)
    return -(f.T @ r) / packing.L**2


def pressure(packing, model: ContactModel) -> float:
    """Virial pressure P = -(sigma_xx + sigma_yy) / 2 = (1/(2 L^2)) sum_{i<j} f_ij . r_ij
    [force/d], half the trace of :func:`stress_tensor` with the sign that makes P > 0 for a
    compressed packing (the stress of Eq. 3.16 is tension-positive).

    Parameters
    ----------
    packing : Packing
        State (usually force-balanced); positions in [d], its tangential history xi_T
        enters the history terms.
    model : ContactModel
        Contact law (normal hertz/hooke, tangential hertz/linear, projection on/off).

    Returns
    -------
    float
        P [force/d], positive under compression.
    """
    s = stress_tensor(packing, model)
    return float(-0.5 * (s[0, 0] + s[1, 1]))


@dataclass
class LinearTerms:
    """Everything the linear response needs at one state (:func:`linear_response_terms`).

    Attributes
    ----------
    M : scipy.sparse.csr_matrix (3N, 3N) or None
        The Jacobian (Eq. 3.20) or the Hessian (Eq. 4.20) [force/d]; None when not assembled.
    b : ndarray (3N,)
        dF~/dgamma of the affine step (Eq. 3.37 / 4.38) [force] per unit strain.
    s : ndarray (3N,)
        d sigma / dq (Eq. 3.41 / 4.48) [force/d^2].
    G_A : float
        d sigma / dgamma of the affine step (Eq. 3.42 / 4.43) [force/d].
    geometry : ContactGeometry
        The contact geometry of the state.
    matrix : str
        "jacobian" or "hessian", the choice made.
    stress : str
        "xy" or "sym", the choice made.
    """

    M: sp.csr_matrix
    b: np.ndarray
    s: np.ndarray
    G_A: float
    geometry: ContactGeometry
    matrix: str
    stress: str


def linear_response_terms(packing, model: ContactModel, *, matrix: str = "jacobian",
                          stress: str = "xy", geometry: ContactGeometry | None = None,
                          xn_floor: float | None = None, assemble_matrix: bool = True
                          ) -> LinearTerms:
    """M, b, s and G_A of one state from a single pass over the contacts (Eqs. 3.33-3.42,
    4.37-4.49).

    The same values as :func:`jacobian` / :func:`hessian`, :func:`affine_force_derivative`,
    :func:`stress_gradient` and :func:`affine_rigidity` with the same ``matrix`` and
    ``stress``, with the contact geometry computed once and the contact matrices K once per
    kind.

    Parameters
    ----------
    packing : Packing
        State (usually force-balanced); positions in [d], its tangential history xi_T
        enters the history terms.
    model : ContactModel
        Contact law (normal hertz/hooke, tangential hertz/linear, projection on/off).
    matrix : {"jacobian", "hessian"}
        Kernel Jacobian (Eq. 3.20) or Hessian (Eq. 4.20).
    stress : {"xy", "sym"}
        sigma_xy of Eq. (3.16) or the symmetrised stress of Eq. (4.15).
    geometry : ContactGeometry, optional
    xn_floor : float, optional
        Guard of the xi_N^{-1/2} factor [d].
    assemble_matrix : bool
        False leaves ``M`` None (the caller has it).

    Returns
    -------
    LinearTerms
        M [force/d], b [force], s [force/d^2], G_A [force/d] of this state.
    """
    _check_model(model)
    _check_choice("stress", stress, STRESSES)
    kmat, kaff = _kinds(matrix)
    n = packing.n
    cg = contact_geometry(packing, model, xn_floor=xn_floor) if geometry is None else geometry
    K = contact_matrices(cg, model, kmat)
    K0 = contact_matrices(cg, model, kaff)
    M = assemble(cg, K, n) if assemble_matrix else None
    return LinearTerms(M, _b(cg, K0, n), _s(cg, K, n, packing.L, stress),
                       _ga(cg, K0, packing.L, stress), cg, matrix, stress)
