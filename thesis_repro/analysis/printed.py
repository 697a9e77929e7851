"""The thesis's formulas exactly as printed, kept so that their errors stay measurable.

Nothing here is used to compute a result of the package; the chapters and tests compare these
with the corrected, kernel-derived quantities of :mod:`thesis_repro.analysis.matrices` and
:mod:`thesis_repro.analysis.rigidity`, and with finite differences (:mod:`thesis_repro.analysis.fd`).

* **App. B** (Eqs. B.25-B.60): :func:`printed_jacobian` assembles a (3N, 3N) matrix from the
  printed elements (the corrections are listed in the :mod:`thesis_repro.analysis.matrices` docstring).
  Reading of the printed symbols: n = n_ij = (r_i - r_j)/|r_i - r_j|, xi_N the overlap, the
  vector xi_T the tangential spring the kernel uses (``ContactGeometry.e0``), xi_T = |xi_T|,
  and the product "xi_T t_ij" is either ``-xi_T`` (``substitution="literal"``: t_ij =
  -xi_T/|xi_T| as defined after Eq. 3.9) or ``+xi_T`` (``substitution="plus"``: the reading under
  which B.23 is consistent with B.12).  For the pair seen from j, n_ji = -n_ij and
  xi_T,ji = -xi_T,ij.  The printed formulas are Hertz formulas (B.1-B.2); they are evaluated with
  the model's k_N and k_T, so they apply to the Hertz normal law with the Hertz-scaled
  tangential spring only.
* **Sec. 3.3.2 / App. C**: the modified matrix J~ of Eqs. (3.38)-(3.39) or of App. C
  (Eqs. C.8-C.10, which keep the off-diagonal blocks) (:func:`thesis_jtilde`), the vector Xi of
  Eq. (3.37) built from the normal Jacobian J_N (:func:`thesis_xi`), Theta of Eq. (3.47)
  (:func:`thesis_theta`), G_A of Eq. (3.42) (:func:`thesis_affine`) and
  G_NA = -(1/L^2) sum'_n <L~_n|Xi><Theta|R~_n>/lambda~_n of Eq. (3.46)
  (:func:`thesis_nonaffine`).

Units: rigidity in G* = k_N d^{1/2} (Hertz), lengths in d, t0 = m = 1.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from thesis_repro.analysis.contacts import contact_geometry
from thesis_repro.kernel.model import ContactModel
from thesis_repro.analysis.modes import OMEGA_C, ZERO_MODE_THRESHOLD, eigenmodes, expansion

__all__ = ["OFFDIAG_EQ", "DIAG_EQ", "printed_jacobian", "thesis_jtilde", "thesis_xi",
           "thesis_theta", "thesis_affine", "thesis_nonaffine"]


#: printed equation numbers of the off-diagonal (i != j) and diagonal (i = i) elements
OFFDIAG_EQ = {"xx": ("B.25", "B.26"), "xy": ("B.27", "B.28"), "xl": ("B.29", "B.30"),
              "yx": ("B.31", "B.32"), "yy": ("B.33", "B.34"), "yl": ("B.35", "B.36"),
              "lx": ("B.37", "B.38"), "ly": ("B.39", "B.40"), "ll": ("B.41", "B.42")}
DIAG_EQ = {"xx": ("B.43", "B.44"), "xy": ("B.45", "B.46"), "xl": ("B.47", "B.48"),
           "yx": ("B.49", "B.50"), "yy": ("B.51", "B.52"), "yl": ("B.53", "B.54"),
           "lx": ("B.55", "B.56"), "ly": ("B.57", "B.58"), "ll": ("B.59", "B.60")}


def _printed_blocks(nx, ny, r, xn, tx, ty, kn, kt):
    """Off-diagonal block J_ij and the contribution of pair (i, j) to J_ii, as printed.

    (tx, ty) = the vector "xi_T t_ij".  Returns two arrays (P, 3, 3).
    """
    sq = np.sqrt(xn)
    ah = 0.5 * kt / sq                     # (1/2) k_T xi_N^{-1/2}
    kte = kt * sq
    a = kn * (1.5 + xn / r) * sq
    g = kn * xn * sq / r
    w = nx * ty - ny * tx                  # (n^x t^y - n^y t^x) xi_T
    P = len(r)
    O = np.zeros((P, 3, 3))
    O[:, 0, 0] = g - a * nx**2 + kte * ny**2 + ah * nx * tx          # B.25 + B.26
    O[:, 0, 1] = -a * nx * ny + kte * nx * ny + ah * nx * ty         # B.27 + B.28
    O[:, 0, 2] = kte * ny + ah * nx * w                              # B.29 + B.30
    O[:, 1, 0] = -a * nx * ny + kte * nx * ny + ah * ny * tx         # B.31 + B.32
    O[:, 1, 1] = g - a * ny**2 - kte * nx**2 + ah * ny * ty          # B.33 + B.34
    O[:, 1, 2] = -kte * nx + ah * ny * w                             # B.35 + B.36
    O[:, 2, 0] = -kte * ny                                           # B.37 + B.38
    O[:, 2, 1] = kte * nx                                            # B.39 + B.40
    O[:, 2, 2] = kte                                                 # B.41 + B.42
    Dg = np.zeros((P, 3, 3))
    Dg[:, 0, 0] = -(g - a * nx**2) - (-kte * ny**2 + ah * nx * tx)   # B.43 + B.44
    Dg[:, 0, 1] = -(-a * nx * ny) - (kte * nx * ny + ah * nx * ty)   # B.45 + B.46
    Dg[:, 0, 2] = kte * ny + 0.5 / sq * nx * w                       # B.47 + B.48 (no k_T)
    Dg[:, 1, 0] = -(-a * nx * ny) - (kte * nx * ny + ah * ny * tx)   # B.49 + B.50
    Dg[:, 1, 1] = -(g - a * ny**2) - (-kte * nx**2 + ah * ny * ty)   # B.51 + B.52
    Dg[:, 1, 2] = -(kte * nx + ah * ny * w)                          # B.53 + B.54
    Dg[:, 2, 0] = kte * ny                                           # B.55 + B.56
    Dg[:, 2, 1] = -kte * nx                                          # B.57 + B.58
    Dg[:, 2, 2] = kte                                                # B.59 + B.60
    return O, Dg


def printed_jacobian(packing, model: ContactModel, substitution: str = "literal") -> sp.csr_matrix:
    """J assembled from the printed App. B elements (B.25-B.60), shape (3N, 3N).

    Parameters
    ----------
    packing : Packing
        The state (positions [d], history xi_T [d]).
    model : ContactModel
        Must have a Hertz normal law and the Hertz-scaled tangential spring (B.1-B.2).
    substitution : {"literal", "plus"}
        How "xi_T t_ij" is read: ``-xi_T`` (t = -xi_T/|xi_T|, literal) or ``+xi_T``.

    Returns
    -------
    scipy.sparse.csr_matrix, shape (3N, 3N)
        The printed J [k_N d^{1/2}], order [x_0, y_0, l_0, x_1, ...].

    Raises
    ------
    ValueError
        If ``model`` is not the Hertz law with the Hertz-scaled spring, or ``substitution``
        is not one of the two readings.
    """
    if not isinstance(model, ContactModel):
        raise ValueError(f"model must be a ContactModel, got {type(model).__name__}")
    if model.normal != "hertz" or (model.frictional and model.tangential != "hertz"):
        raise ValueError("App. B is printed for the Hertz normal law with the Hertz-scaled "
                         "tangential spring (normal='hertz', tangential='hertz')")
    if substitution not in ("literal", "plus"):
        raise ValueError(f"substitution must be 'literal' or 'plus', got {substitution!r}")
    ca = contact_geometry(packing, model)
    sgn = -1.0 if substitution == "literal" else 1.0
    kt = model.kt if model.frictional else 0.0
    rows, cols, data = [], [], []
    a = np.arange(3)
    for side in (0, 1):          # pair seen from i (n_ij, xi_ij) and from j (-n, -xi)
        s = 1.0 if side == 0 else -1.0
        a_idx, b_idx = (ca.i, ca.j) if side == 0 else (ca.j, ca.i)
        n = s * ca.n
        tv = sgn * s * ca.e0
        O, Dg = _printed_blocks(n[:, 0], n[:, 1], ca.r, ca.xn, tv[:, 0], tv[:, 1],
                                model.kn, kt)
        for (bi, bj), B in (((a_idx, b_idx), O), ((a_idx, a_idx), Dg)):
            rows.append((3 * bi[:, None, None] + a[None, :, None] + 0 * a[None, None, :]).ravel())
            cols.append((3 * bj[:, None, None] + a[None, None, :] + 0 * a[None, :, None]).ravel())
            data.append(B.ravel())
    N3 = 3 * packing.n
    M = sp.coo_matrix((np.concatenate(data), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(N3, N3)).tocsr()
    M.sum_duplicates()
    return M


def _pair_geometry(packing):
    cg = contact_geometry(packing)
    return cg.i, cg.j, cg.ry


def thesis_jtilde(J, n: int, variant: str = "3.39"):
    """Modified Jacobian J~ (dense copy).

    ``variant="3.39"``: Eqs. (3.38)-(3.39) as printed — J~_ii^{l zeta} = -J_ii^{l zeta} and,
    for i != j, J~_ij^{zeta l} = -J_ij^{zeta l} (zeta = x, y).
    ``variant="C"``: Eqs. (C.8)-(C.10) — only the diagonal J~_ii^{l zeta} flipped; C.10 restates
    C.9 through J_ji^{zeta l} = -J_ij^{zeta l}, so the off-diagonal blocks are unchanged.

    Parameters
    ----------
    J : (3N, 3N) ndarray or scipy.sparse matrix
        Jacobian of Eq. (3.20) [k_N d^{1/2}]; not modified.
    n : int
        Number of grains N.
    variant : {"3.39", "C"}
        Which printed definition of J~.

    Returns
    -------
    ndarray, shape (3N, 3N)
        J~ [k_N d^{1/2}].
    """
    if variant not in ("3.39", "C"):
        raise ValueError(f"variant must be '3.39' or 'C', got {variant!r}")
    A = J.toarray() if sp.issparse(J) else np.array(J, dtype=np.float64)
    if A.shape != (3 * n, 3 * n):
        raise ValueError(f"J must be ({3 * n}, {3 * n}), got {A.shape}")
    i = np.arange(n)
    for z in (0, 1):
        A[3 * i + 2, 3 * i + z] *= -1.0                 # (3.38) / (C.8)
    if variant == "3.39":
        B = A.reshape(n, 3, n, 3)
        diag = B[i, :, i, :].copy()
        B[:, 0:2, :, 2] *= -1.0                         # (3.39), i != j ...
        B[i, :, i, :] = diag                            # ... diagonal blocks restored
    return A


def _pair_block_entries(A, rows_grain, cols_grain, a, b):
    """A[3*rows+a, 3*cols+b] for arrays of grains (dense or sparse A)."""
    r = 3 * rows_grain + a
    c = 3 * cols_grain + b
    if sp.issparse(A):
        return np.asarray(A.tocsr()[r, c]).ravel()
    return A[r, c]


def thesis_xi(JN, packing) -> np.ndarray:
    """|Xi> of Eq. (3.37): Xi_i^alpha = sum_{j != i} J_N,ji^{alpha x} r_ij^y (3N,).

    ``JN`` in the sign of Eq. (3.20) (-dF~_N/dq), the same convention as J~ (Eqs. 3.38-3.39), so
    that Eq. (C.14) J~ u = Xi is the force balance J u = b when J~ = J (then Xi = b at
    xi_T = 0).  With J_N of Eq. (3.27) (no minus sign) Xi = -b and Eq. (3.46) would give G_NA
    with the opposite sign (> 0 at small k_T/k_N), contradicting the thesis's own Fig. 3.12;
    the consistent sign is therefore the only reading under which the printed formula can hold.

    Parameters
    ----------
    JN : (3N, 3N) ndarray or scipy.sparse matrix
        Normal-force Jacobian in the sign of Eq. (3.20) [k_N d^{1/2}].
    packing : Packing
        The state whose touching pairs and separations r_ij^y [d] enter.

    Returns
    -------
    ndarray (3N,)
        Xi [k_N d^{3/2}] (a force per unit strain), order [x_0, y_0, l_0, ...].
    """
    pi, pj, ry = _pair_geometry(packing)
    xi = np.zeros(3 * packing.n)
    for a in range(3):
        # i = pi, j = pj: J_N[j, i] block, r_ij^y = ry ; i = pj, j = pi: r_ji^y = -ry
        np.add.at(xi, 3 * pi + a, _pair_block_entries(JN, pj, pi, a, 0) * ry)
        np.add.at(xi, 3 * pj + a, -_pair_block_entries(JN, pi, pj, a, 0) * ry)
    return xi


def thesis_theta(Jt, packing) -> np.ndarray:
    """<Theta| of Eq. (3.47): Theta_i^alpha = sum_{j != i} r_ij^y J~_ji^{x alpha} (3N,).

    Parameters
    ----------
    Jt : (3N, 3N) ndarray or scipy.sparse matrix
        Modified Jacobian J~ (:func:`thesis_jtilde`) [k_N d^{1/2}].
    packing : Packing
        The state whose touching pairs and separations r_ij^y [d] enter.

    Returns
    -------
    ndarray (3N,)
        Theta [k_N d^{3/2}]; -Theta / L^2 is the stress gradient of Eq. (3.46).
    """
    pi, pj, ry = _pair_geometry(packing)
    th = np.zeros(3 * packing.n)
    for a in range(3):
        np.add.at(th, 3 * pi + a, _pair_block_entries(Jt, pj, pi, 0, a) * ry)
        np.add.at(th, 3 * pj + a, -_pair_block_entries(Jt, pi, pj, 0, a) * ry)
    return th


def thesis_affine(JN, packing, *, sign: str = "3.27") -> float:
    """G_A as printed in Eq. (3.42): (1/2L^2) sum_{i != j} (r_ij^y)^2 J_N,ji^{xx} [G*].

    ``JN`` is the normal-force Jacobian in the convention of Eq. (3.20) (-dF~/dq, as returned by
    ``matrices.jacobian`` for the frictionless model).  Eq. (3.27) defines J_N without the minus
    sign (+df_N/dq_j); ``sign="3.27"`` (default) uses that definition and gives the affine
    derivative of the stress (> 0 for a compressed packing); ``sign="3.20"`` inserts J_N with
    the minus sign of Eq. (3.20) and gives exactly -G_A.

    Parameters
    ----------
    JN : (3N, 3N) ndarray or scipy.sparse matrix
        Normal-force Jacobian in the sign of Eq. (3.20) [k_N d^{1/2}].
    packing : Packing
        The state whose touching pairs, r_ij^y [d] and box side L [d] enter.
    sign : {"3.27", "3.20"}
        Which definition of J_N is inserted into Eq. (3.42).

    Returns
    -------
    float
        G_A as printed [G*].
    """
    if sign not in ("3.27", "3.20"):
        raise ValueError(f"sign must be '3.27' or '3.20', got {sign!r}")
    pi, pj, ry = _pair_geometry(packing)
    e1 = _pair_block_entries(JN, pj, pi, 0, 0)
    e2 = _pair_block_entries(JN, pi, pj, 0, 0)
    val = float(np.sum(ry ** 2 * (e1 + e2)) / (2 * packing.L ** 2))
    return -val if sign == "3.27" else val


def thesis_nonaffine(J, JN, packing, *, variant: str = "3.39", mass=None,
                     threshold: float = ZERO_MODE_THRESHOLD, omega_c: float = OMEGA_C):
    """G_NA of Eq. (3.46) with J~ (Eqs. 3.38-3.39 or C.8-C.10), Xi (3.37), Theta (3.47).

    The eigen-decomposition is of J~ itself as printed (``mass=None``) or of M^{-1} J~.

    Parameters
    ----------
    J : (3N, 3N) ndarray or scipy.sparse matrix
        Jacobian of Eq. (3.20) [k_N d^{1/2}].
    JN : (3N, 3N) ndarray or scipy.sparse matrix
        Normal-force Jacobian in the sign of Eq. (3.20) [k_N d^{1/2}].
    packing : Packing
        The state (touching pairs, r_ij^y [d], box side L [d]).
    variant : {"3.39", "C"}
        Definition of J~ (:func:`thesis_jtilde`).
    mass : ndarray (3N,), optional
        Diagonal of M [m] (:func:`thesis_repro.analysis.modes.mass_vector`); None decomposes J~.
    threshold : float
        Zero-mode threshold on Re lambda [1/t0^2 with M; k_N d^{1/2} without] (Sec. 3.3.2).
    omega_c : float
        Region I / II boundary [1/t0] (Sec. 3.4.2).

    Returns
    -------
    EigenResult
        G_NA [G*] and its parts (u is the mode sum of Eq. 3.40).
    dict
        The vectors ``"Xi"``, ``"Theta"``, the matrix ``"Jtilde"`` and the ``"modes"``.
    """
    n = packing.n
    Jt = thesis_jtilde(J, n, variant)
    Xi = thesis_xi(JN, packing)
    Th = thesis_theta(Jt, packing)
    md = eigenmodes(Jt, mass)
    res = expansion(md, Xi, Th, mass=mass, threshold=threshold, omega_c=omega_c,
                    prefactor=-1.0 / packing.L ** 2)
    return res, {"Xi": Xi, "Theta": Th, "Jtilde": Jt, "modes": md}
