"""The Jacobian exactly as printed in App. B (Eqs. B.25-B.60), for element-by-element checks.

:func:`printed_jacobian` assembles a (3N, 3N) matrix from the printed elements, so that the
chapter ``appB_hertz_jacobian.py`` can compare each printed element with the finite-difference
Jacobian of the force kernel and with the corrected analytic one
(:func:`thesis_repro.matrices.jacobian`, whose module docstring lists the corrections).

Reading of the printed symbols: n = n_ij = (r_i - r_j)/|r_i - r_j|, xi_N the overlap, the
vector xi_T the tangential spring the kernel uses (``ContactArrays.e0``), xi_T = |xi_T|, and the
product "xi_T t_ij" is either ``-xi_T`` (``substitution="literal"``: t_ij = -xi_T/|xi_T| as
defined after Eq. 3.9) or ``+xi_T`` (``substitution="plus"``: the reading under which B.23 is
consistent with B.12).  For the pair seen from j, n_ji = -n_ij and xi_T,ji = -xi_T,ij.
The printed formulas are Hertz formulas (B.1-B.2); they are evaluated with the model's k_N and
k_T, so they apply to the Hertz normal law with the Hertz-scaled tangential spring only.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .matrices import contact_arrays
from .model import ContactModel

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
        FB state (not changed).
    model : ContactModel
        Must have a Hertz normal law and the Hertz-scaled tangential spring (B.1-B.2).
    substitution : {"literal", "plus"}
        How "xi_T t_ij" is read: ``-xi_T`` (t = -xi_T/|xi_T|, literal) or ``+xi_T``.

    Returns
    -------
    scipy.sparse.csr_matrix
        J = -dF~/dq of the printed formulas [k_N d^{1/2}], in the dof order (x0, y0, l0, ...).
    """
    if not isinstance(model, ContactModel):
        raise ValueError(f"model must be a ContactModel, got {type(model).__name__}")
    if model.normal != "hertz" or (model.frictional and model.tangential != "hertz"):
        raise ValueError("App. B is printed for the Hertz normal law with the Hertz-scaled "
                         "tangential spring (normal='hertz', tangential='hertz')")
    if substitution not in ("literal", "plus"):
        raise ValueError(f"substitution must be 'literal' or 'plus', got {substitution!r}")
    ca = contact_arrays(packing, model)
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
