"""Rigidity of a force-balanced state: G = G_A + G_NA by linear response (Sec. 3.3.2, App. C,
Sec. 4.3, Eqs. 4.37-4.51; SPEC §3), for both contact laws, and by simulation (Eq. 3.18).

:func:`rigidity` is the one linear-response routine.  After an affine step Delta gamma
(x_i += Delta gamma y_i, offset += Delta gamma L, xi_T kept) the generalized force is
F~ = b Delta gamma (b = dF~/dgamma of the affine step); relaxing by a non-affine displacement
u Delta gamma changes it by -M u Delta gamma, so force balance (Eq. 3.33) is M u = b and

    G = G_A + G_NA,   G_A = d sigma/d gamma |_affine (Eqs. 3.42, 4.43 / 4.49),
                      G_NA = <s|u> = sum'_n <s|Phi_n><Phi_n|b> / lambda_n (Eqs. 3.40, 4.47),

with s = d sigma / dq.  The physics options are arguments:

* ``matrix``: "jacobian" — M = J, the exact derivative of the force kernel with its history
  terms (Ch. 3's linear response, and the exact check of Ch. 4); "hessian" — the Hessian of
  Eq. (4.20) with the thesis's |Xi> of Eq. (4.38) (normal part only), Ch. 4's analysis.
* ``stress``: "xy" — sigma_xy of Eq. (3.16) (Ch. 3); "sym" — the symmetrised stress of
  Eq. (4.15) (Ch. 4's g).
* ``method``: "solve" — the pinned sparse solve (:func:`solve_pinned`); "eig" — the
  eigen-expansion of Eq. (4.47) with dense ``eigh`` (symmetric matrix: Hessian only),
  excluding lambda_n <= 1e-12.

The pinned solve works on the active coordinates (grains with contacts; l only with friction),
removes x, y of the first active grain (the translational zero modes, App. A) and factors the
rest with SuperLU in symmetric mode (minimum-degree ordering of M^T + M, diagonal pivots
preferred), falling back to COLAMD with partial pivoting and then to dense least squares (or a
ValueError) when the residual stays above ``rcond``.

Ch. 3's aggregate :func:`linear_response` adds the eigen-expansion of M^{-1} J
(:func:`thesis_repro.analysis.modes.nonaffine_eigen`, Regions I/II of Eqs. 3.55-3.56) and the thesis's
printed formula (:mod:`thesis_repro.analysis.printed`).  :func:`thesis_repro.protocols.shear.simulated_rigidity` is the numerical
experiment of Eq. (3.18): step strain Delta gamma = 1e-6 and relaxation to |F~| < F_Th, with
FIRE and tangential history (the thesis's damped dynamics needs more than 2e6 steps after a
1e-6 step at N = 64; both stop at the same FB criterion, and the linear response does not
depend on the path as long as no contact opens or closes and there is no slip).
:func:`lambda_min` is the smallest non-zero Hessian eigenvalue (Eq. 4.33), :func:`sigma_theory`
the theory stress of Eq. (4.51).

Units: rigidity and stress in force / length (G* = k_N d^{1/2} for Hertz, k_N for Hooke),
lengths in d, t0 = m = 1.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from thesis_repro.analysis._threads import blas_threads
from thesis_repro.analysis.contacts import active_dofs, contact_geometry
from thesis_repro.kernel.guards import check_finite, check_matrix, check_model, check_packing
from thesis_repro.analysis.matrices import LinearTerms, hessian, jacobian, linear_response_terms
from thesis_repro.kernel.model import ContactModel
from thesis_repro.analysis.modes import (  # noqa: F401  (UnjammedWarning: re-exported)
    OMEGA_C, ZERO_MODE_THRESHOLD, UnjammedWarning, eigenmodes, nonaffine_eigen)
from thesis_repro.analysis.rattlers import touching_pairs

__all__ = ["Rigidity", "rigidity", "solve_pinned", "PinnedFactor", "splu_symmetric",
           "nonaffine_direct", "derivatives", "linear_response", "lambda_min", "sigma_theory",
           "jamming_check", "JammingCheck", "unjammed_message",
           "OMEGA_C"]


# --- result ------------------------------------------------------------------------------------

@dataclass
class Rigidity:
    """Linear-response rigidity of one state (:func:`rigidity`).

    Attributes
    ----------
    G, G_A, G_NA : float
        G = G_A + G_NA [force/d] (G_A, G NaN from :func:`nonaffine_direct`, which has no G_A).
    u : (3N,) ndarray
        Non-affine relaxation rate dq/dgamma [d] (zero off ``dofs``); pinned gauge (zero at
        the pinned x, y) unless a mass vector was given, then the mass-weighted mean
        translation of the solved grains is removed.
    residual : float
        ||M u - b|| / ||b|| on the solved coordinates.
    dofs : ndarray of int
        Coordinates solved for.
    pinned : tuple of int
        The two flat indices fixed to remove the translations (empty for ``method="eig"``).
    matrix, stress, method : str
        The choices made.
    M : sparse matrix or None
        The assembled Jacobian or Hessian (3N x 3N), for reuse.
    factor : PinnedFactor or None
        The LU used (None when an approximate inverse sufficed, for "eig" or the fallbacks).
    """

    G: float
    G_A: float
    G_NA: float
    u: np.ndarray
    residual: float
    dofs: np.ndarray
    pinned: tuple = ()
    matrix: str = "jacobian"
    stress: str = "xy"
    method: str = "solve"
    M: object = None
    factor: object = None


# --- the one pinned solver ---------------------------------------------------------------------

def _pinned(dofs):
    """(pin, keep): the local positions of x, y of the first active grain (pinned to fix the
    translation) and of the other active coordinates."""
    pin = np.flatnonzero((dofs % 3) < 2)[:2]
    keep = np.setdiff1d(np.arange(len(dofs)), pin)
    return pin, keep


def splu_symmetric(M):
    """SuperLU factorization for a matrix with symmetric sparsity pattern and a dominant
    diagonal (Hessian, kernel Jacobian, H + sigma I on the active coordinates).

    Minimum-degree ordering of M^T + M with SuperLU's symmetric mode (diagonal pivots
    preferred, threshold 0.1: a row exchange only where the diagonal is below a tenth of its
    column).  The default partial pivoting (threshold 1) destroys the symmetric ordering:
    measured at N = 1024 (3070 active coordinates) 52 ms against 12 ms per factorization, the
    same fill (3.0e5 entries in L + U) and the same residual.

    Parameters
    ----------
    M : scipy.sparse matrix, square
        The matrix to factor (any units; e.g. the active block of H or J [force/d]).

    Returns
    -------
    scipy.sparse.linalg.SuperLU
        The factorization; ``.solve(r)`` solves M x = r.
    """
    return spla.splu(M.tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.1,
                     options=dict(SymmetricMode=True))


class PinnedFactor:
    """Sparse LU (SuperLU, minimum-degree ordering of M^T + M) of the active block of M with the
    translation pinned, as an approximate inverse on the whole active block.

    ``solve(r)`` returns u with u[pin] = 0 and M_kk u_k = r_k; for a right-hand side orthogonal
    to the translations (every force-like vector: sum_i F_i = 0) this solves the whole active
    system, since the pinned rows are then implied by the others.

    Parameters
    ----------
    Mk : scipy.sparse matrix
        The active block with the pinned rows and columns removed, M[keep][:, keep] [force/d].
    dofs : ndarray of int
        The active coordinates (flat indices 3 i + alpha) of the full system.
    pin : ndarray of int
        Local positions (in ``dofs``) of the pinned x, y.
    keep : ndarray of int
        Local positions (in ``dofs``) of the other active coordinates.
    """

    def __init__(self, Mk, dofs, pin, keep):
        self.dofs, self.pin, self.keep = dofs, pin, keep
        self.lu = splu_symmetric(Mk)

    def solve(self, r):
        """Apply the approximate inverse to a right-hand side on the active coordinates.

        Parameters
        ----------
        r : ndarray (len(dofs),)
            Right-hand side on ``dofs`` (a force-like vector) [force].

        Returns
        -------
        ndarray (len(dofs),)
            u with u[pin] = 0 and M_kk u_k = r_k [d] (per unit strain when r = b).
        """
        u = np.zeros(len(self.dofs))
        u[self.keep] = self.lu.solve(r[self.keep])
        return u


def _refine(Ms, bs, solve, pin, *, max_iter: int = 12, rtol: float = 1e-15):
    """Iterative refinement u <- u + solve(bs - Ms u) with an approximate inverse ``solve`` of the
    active block Ms (e.g. the LU of a nearby matrix, or of Ms + sigma I).

    Stops when ||r|| <= rtol ||bs|| or when the residual no longer halves; returns u in the
    gauge of the pinned solve (the rigid translation that makes u vanish at ``pin`` removed;
    Ms annihilates translations) and ||r|| / ||bs||, or (None, ratio) when the residual did not
    reach 1e-13 ||bs|| (the caller then factors Ms itself).
    """
    nb = max(np.linalg.norm(bs), 1e-300)
    u = solve(bs)
    r = bs - Ms @ u
    rn = np.linalg.norm(r)
    for _ in range(max_iter):
        if rn <= rtol * nb:
            break
        du = solve(r)
        u2 = u + du
        r2 = bs - Ms @ u2
        rn2 = np.linalg.norm(r2)
        if not rn2 < 0.5 * rn:
            if rn2 < rn:
                u, rn = u2, rn2
            break
        u, r, rn = u2, r2, rn2
    if not (np.all(np.isfinite(u)) and rn <= 1e-13 * nb):
        return None, rn / nb
    return u, rn / nb


def _gauge(u, dofs, pin):
    """Remove the rigid translation that makes u vanish at the pinned x, y coordinates."""
    u = u.copy()
    comp = dofs % 3
    for p_ in pin:
        a = comp[p_]
        u[comp == a] -= u[p_]
    return u


def _resid(Ms, u, bs):
    nb = np.linalg.norm(bs)
    return float(np.linalg.norm(Ms @ u - bs) / nb) if nb > 0 else 0.0


def solve_pinned(M, b, dofs, *, Ms=None, approx=None, rcond: float = 1e-8,
                 singular: str = "lstsq", pin: bool = True):
    """Solve M u = b on ``dofs`` with the translation fixed by pinning x, y of the first grain.

    Parameters
    ----------
    M : sparse (3N, 3N)
        Jacobian or Hessian [force/d].
    b : (3N,) ndarray
        Right-hand side (a force-like vector, sum_i b_i = 0) [force].
    dofs : ndarray of int
        Coordinates to solve for (the others get u = 0).
    Ms : sparse, optional
        M[dofs][:, dofs] if the caller has it.
    approx : callable, optional
        An approximate inverse r -> u of Ms (e.g. the LU of H + sigma I from
        :func:`lambda_min`, or of the Jacobian of a nearby state), refined iteratively
        (:func:`_refine`) to the residual a direct solve reaches; if it does not get there,
        Ms is factored as without it.
    rcond : float
        Largest accepted relative residual of a factorization before the next fallback.
    singular : {"lstsq", "raise"}
        When SuperLU (symmetric mode, then COLAMD) leaves a residual above ``rcond`` (floppy
        modes beyond the translations): dense least squares, or a ValueError.
    pin : bool
        Remove x, y of the first grain (default).  False solves the whole block.

    Returns
    -------
    u : (3N,) ndarray
        Pinned gauge (u = 0 at the pinned coordinates) [units of b / M].
    residual : float
        ||Ms u - bs|| / ||bs||.
    factor : PinnedFactor or None
    pinned : tuple of int
        Flat indices of the pinned coordinates.
    """
    if singular not in ("lstsq", "raise"):
        raise ValueError(f"singular must be 'lstsq' or 'raise', got {singular!r}")
    dofs = np.asarray(dofs, np.int64)
    if pin:
        pin_, keep = _pinned(dofs)
        if pin_.size < 2:
            raise ValueError("no grain with x and y kept; nothing to pin")
    else:
        pin_, keep = np.zeros(0, np.int64), np.arange(len(dofs))
    if Ms is None:
        Ms = M[dofs][:, dofs].tocsr()
    bs = b[dofs]
    u, fac = None, None
    if approx is not None:
        u, _ = _refine(Ms, bs, approx, pin_)
        if u is not None:
            u = _gauge(u, dofs, pin_)
    if u is None:
        try:
            fac = PinnedFactor(Ms[keep][:, keep].tocsc(), dofs, pin_, keep)
            u = fac.solve(bs)
        except RuntimeError:          # exactly singular
            u = np.full(len(dofs), np.nan)
        res = _resid(Ms, u, bs)
        if not (np.all(np.isfinite(u)) and res <= rcond):
            # a pivot too small for a strongly non-symmetric matrix: partial pivoting
            fac = None
            try:
                u = np.zeros(len(dofs))
                u[keep] = spla.splu(Ms[keep][:, keep].tocsc(), permc_spec="COLAMD").solve(bs[keep])
            except RuntimeError:
                u = np.full(len(dofs), np.nan)
    res = _resid(Ms, u, bs)
    if not np.all(np.isfinite(u)) or res > rcond:
        if singular == "raise":
            raise ValueError(f"the pinned solve failed: relative residual {res:.3e} > rcond "
                             f"{rcond:.1e}: floppy modes beyond the translations — remove "
                             "rattler dof, or the packing is not jammed (jamming_check; "
                             "compress to a higher phi)")
        # singular beyond translations (e.g. a floppy grain): least squares on the dense block
        u = np.linalg.lstsq(Ms.toarray(), bs, rcond=None)[0]
        res = _resid(Ms, u, bs)
        fac = None
    out = np.zeros(M.shape[0])
    out[dofs] = u
    return out, res, fac, tuple(int(dofs[p]) for p in pin_)


def _translation_project(u, dofs, mass):
    """Remove the mass-weighted (plain when ``mass`` is None) mean x and y displacement of
    the solved grains.  ``dofs``: flat coordinates 3 i + alpha of the solved grains (indices;
    a boolean mask over the 3N coordinates is taken as the coordinates it selects)."""
    u = u.copy()
    dofs = np.asarray(dofs)
    if dofs.dtype == bool:
        dofs = np.flatnonzero(dofs)
    comp = dofs % 3
    for a in (0, 1):
        idx = dofs[comp == a]
        if idx.size:
            w = np.ones(idx.size) if mass is None else mass[idx]
            u[idx] -= np.sum(w * u[idx]) / np.sum(w)
    return u


# --- rigidity ---------------------------------------------------------------------------------

def rigidity(packing, model: ContactModel, *, matrix: str = "jacobian", stress: str = "xy",
             method: str = "solve", mass=None, dofs=None, approx=None, geometry=None,
             terms: LinearTerms | None = None, M=None, singular: str = "lstsq",
             rcond: float = 1e-8) -> Rigidity:
    """Linear-response rigidity G = G_A + G_NA at the current (force-balanced) state
    (Eqs. 3.33-3.42 for Ch. 3, 4.37-4.49 for Ch. 4) [force/d].

    Parameters
    ----------
    packing : Packing
        Force-balanced state (not modified).
    model : ContactModel
        Any contact law of the package.
    matrix : {"jacobian", "hessian"}
        "jacobian": the exact derivative of the force kernel (history terms included);
        "hessian": the thesis's Ch. 4 analysis (Hessian of Eq. 4.20, |Xi> of Eq. 4.38).
    stress : {"xy", "sym"}
        sigma_xy of Eq. (3.16) or the symmetrised stress of Eq. (4.15).
    method : {"solve", "eig"}
        "solve": :func:`solve_pinned`; "eig": the eigen-expansion of the active block,
        excluding lambda_n <= 1e-12 (Sec. 3.3.2) -- for ``matrix="hessian"`` Eq. (4.47) with
        dense ``eigh``, for ``matrix="jacobian"`` Eq. (3.40) with the left and right
        eigenvectors of M^{-1} J (M from ``mass``; J itself when ``mass`` is None).
    mass : (3N,) ndarray, optional
        Weights of the translation removed from u [m] (the generalized masses for the
        centre-of-mass frame of Ch. 3); None keeps the pinned gauge.
    dofs : ndarray of int, optional
        Coordinates to solve for (default :func:`thesis_repro.analysis.contacts.active_dofs`).
    approx : callable, optional
        ``method="solve"`` only: an approximate inverse of the active block, refined instead of
        a new factorization (same G to round-off).
    geometry : ContactGeometry, optional
        :func:`thesis_repro.analysis.contacts.contact_geometry` of this state and model.
    terms : LinearTerms, optional
        :func:`thesis_repro.analysis.matrices.linear_response_terms` of this state (M, b, s, G_A).
    M : sparse matrix, optional
        The assembled matrix of this state, if the caller has it.
    singular : {"lstsq", "raise"}
        Fallback when the factorizations leave a residual above ``rcond``
        (:func:`solve_pinned`).
    rcond : float
        Largest accepted relative residual of a factorization [dimensionless]
        (:func:`solve_pinned`).

    Returns
    -------
    Rigidity
        G, G_A, G_NA [force/d], u [d] and the solve's residual.
    """
    if method not in ("solve", "eig"):
        raise ValueError(f"method must be 'solve' or 'eig', got {method!r}")
    if matrix not in ("jacobian", "hessian"):
        raise ValueError(f"matrix must be 'jacobian' or 'hessian', got {matrix!r}")
    if terms is None:
        terms = linear_response_terms(packing, model, matrix=matrix, stress=stress,
                                      geometry=geometry, assemble_matrix=M is None)
    geometry = terms.geometry if geometry is None else geometry
    if M is None:
        M = terms.M
    b, s = terms.b, terms.s
    n = packing.n
    if dofs is None:
        dofs = active_dofs(packing, model, geometry=geometry)
    dofs = np.asarray(dofs, np.int64)
    fac, pinned = None, ()
    if method == "solve":
        u, res, fac, pinned = solve_pinned(M, b, dofs, approx=approx, singular=singular,
                                           rcond=rcond)
    elif matrix == "hessian":       # symmetric: Eq. (4.47) with eigh
        Md = M[dofs][:, dofs].toarray()
        with blas_threads(1):
            lam, phi = np.linalg.eigh(0.5 * (Md + Md.T))
        keep = lam > ZERO_MODE_THRESHOLD
        coef = (phi[:, keep].T @ b[dofs]) / lam[keep]
        u = np.zeros(3 * n)
        u[dofs] = phi[:, keep] @ coef
        res = float(np.linalg.norm(Md @ u[dofs] - b[dofs]) / max(np.linalg.norm(b), 1e-300))
    else:                           # the non-symmetric Jacobian: Eq. (3.40), M^{-1} J modes
        Md = M[dofs][:, dofs].toarray()
        md = None if mass is None else np.asarray(mass, float).ravel()[dofs]
        with blas_threads(1):
            er = nonaffine_eigen(Md, b[dofs], s[dofs], mass=md)
        u = np.zeros(3 * n)
        u[dofs] = er.u
        res = float(np.linalg.norm(Md @ u[dofs] - b[dofs]) / max(np.linalg.norm(b), 1e-300))
    if mass is not None:
        u = _translation_project(u, dofs, np.asarray(mass, float).ravel())
    gNA = float(s @ u)
    return Rigidity(terms.G_A + gNA, terms.G_A, gNA, u, float(res), dofs, pinned, matrix,
                    terms.stress, method, M, fac)


def nonaffine_direct(J, b, s, *, keep=None, mass=None, pin: bool = True,
                     rcond: float = 1e-8) -> Rigidity:
    """G_NA = s . u with J u = b (Eq. 3.33 as force balance after the affine step), for given
    matrices (:func:`solve_pinned` with ``singular="raise"``).

    Parameters
    ----------
    J : (3N, 3N) sparse or dense
        Jacobian or Hessian [force/d].
    b : (3N,) array
        dF~/dgamma of the affine step [force].
    s : (3N,) array
        d sigma / dq [force/d^2].
    keep : (3N,) bool, optional
        Dof to solve for (e.g. non-rattlers).  Default: every dof whose row or column of J has a
        nonzero entry (grains without contacts and the rotations of a frictionless packing drop
        out).  The removed dof get u = 0.
    mass : (3N,) array, optional
        Weights of the translation projection [m] (centre-of-mass frame); None: plain mean.
    pin : bool
        Remove x and y of the first kept grain (the translational zero modes, App. A).
    rcond : float
        Maximum accepted relative residual; above it a ValueError says that the kept block is
        singular (floppy modes beyond translations: pass ``keep`` without rattlers).

    Returns
    -------
    Rigidity
        With G_A and G NaN (not known from the matrices alone).
    """
    J = sp.csr_matrix(J) if not sp.issparse(J) else J.tocsr()
    n3 = J.shape[0]
    b = np.asarray(b, dtype=np.float64).ravel()
    s = np.asarray(s, dtype=np.float64).ravel()
    if J.shape != (n3, n3) or b.shape != (n3,) or s.shape != (n3,):
        raise ValueError(f"J must be square and b, s of length {n3}")
    check_matrix("J", J)
    check_finite("b", b)
    check_finite("s", s)
    if keep is None:
        a = abs(J)
        keep = (np.asarray(a.sum(axis=1)).ravel() > 0) | (np.asarray(a.sum(axis=0)).ravel() > 0)
    keep = np.asarray(keep, bool)
    if keep.shape != (n3,):
        raise ValueError(f"keep must have {n3} entries")
    dofs = np.flatnonzero(keep)
    if pin and not np.any(keep[0::3] & keep[1::3]):
        raise ValueError("no grain with x and y kept; nothing to pin")
    u, res, _, pinned = solve_pinned(J, b, dofs, rcond=rcond, singular="raise", pin=pin)
    u = _translation_project(u, dofs, None if mass is None else np.asarray(mass).ravel())
    return Rigidity(math.nan, math.nan, float(s @ u), u, res, dofs, pinned, method="solve")


def derivatives(packing, model, provider=None, *, normal_part: bool = True) -> dict:
    """Everything Ch. 3's linear response needs at the FB state (Eqs. 3.16, 3.20, 3.33-3.42).

    Parameters
    ----------
    packing : Packing at force balance
    model : ContactModel
    provider : module or namespace, optional
        Supplies ``jacobian``, ``affine_force_derivative``, ``stress_gradient``,
        ``affine_rigidity`` (e.g. finite differences); default: the one-pass
        :func:`thesis_repro.analysis.matrices.linear_response_terms` (matrix "jacobian", stress "xy").
    normal_part : bool
        Also return J_N, the Jacobian of the normal forces alone (model without friction),
        needed by the thesis's Xi (Eq. 3.37) and printed G_A (Eq. 3.42).

    Returns
    -------
    dict with ``J`` (csr 3N x 3N) [force/d], ``JN`` (csr or None), ``b`` = dF~/dgamma (3N,)
    [force], ``s`` = d sigma_xy/dq (3N,) [force/d^2], ``GA`` = d sigma_xy/dgamma of the affine
    step [force/d].
    """
    n3 = 3 * packing.n
    if provider is None:
        t = linear_response_terms(packing, model)
        J, b, s, GA = _as_csr(t.M, n3), t.b, t.s, float(t.G_A)
        JN = jacobian(packing, model.frictionless(), geometry=None) if normal_part else None
    else:
        pr = provider
        J = _as_csr(pr.jacobian(packing, model), n3)
        b = pr.affine_force_derivative(packing, model)
        s = pr.stress_gradient(packing, model)
        GA = float(pr.affine_rigidity(packing, model))
        JN = _as_csr(pr.jacobian(packing, model.frictionless()), n3) if normal_part else None
    b = np.asarray(b, dtype=np.float64).ravel()
    s = np.asarray(s, dtype=np.float64).ravel()
    if b.shape != (n3,) or s.shape != (n3,):
        raise ValueError("affine_force_derivative and stress_gradient must return 3N values")
    return {"J": J, "JN": JN, "b": b, "s": s, "GA": GA}


def _as_csr(J, n3):
    J = sp.csr_matrix(J) if not sp.issparse(J) else J.tocsr()
    if J.shape == (n3, n3):
        return J
    if J.shape == (2 * n3 // 3, 2 * n3 // 3):   # a frictionless (2N, 2N) matrix: embed
        n = n3 // 3
        idx = np.arange(3 * n).reshape(n, 3)[:, :2].ravel()
        P = sp.csr_matrix((np.ones(2 * n), (idx, np.arange(2 * n))), shape=(n3, 2 * n))
        return (P @ J @ P.T).tocsr()
    raise ValueError(f"Jacobian has shape {J.shape}, expected ({n3}, {n3})")


def sigma_theory(sigma_prev: float, g_prev: float, dgamma: float) -> float:
    """sigma_th(gamma + Delta gamma) = sigma(gamma) + g(gamma) Delta gamma (Eq. 4.51) [force/d].

    Parameters
    ----------
    sigma_prev : float
        Stress sigma(gamma) of the previous state [k_N] (force / length).
    g_prev : float
        Rigidity g(gamma) of the previous state [k_N].
    dgamma : float
        Strain increment Delta gamma [dimensionless].

    Returns
    -------
    float
        The theory stress sigma_th [k_N].
    """
    return float(sigma_prev + g_prev * dgamma)


def lambda_min(packing, model: ContactModel, *, method: str = "auto", H=None,
               return_vector: bool = False, dense_max: int = 300, geometry=None, dofs=None,
               return_solver: bool = False):
    """Smallest non-zero eigenvalue of the Hessian (Eq. 4.33) [force/d].

    Zero modes (|lambda| <= 1e-12 k_N: translations, rattlers) are excluded; negative eigenvalues
    beyond that threshold are *returned* (they flag a saddle).

    Parameters
    ----------
    packing : Packing
        Force-balanced state (positions [d]; not modified).
    model : ContactModel
        Contact law of the package.
    method : {"auto", "dense", "shift-invert"}
        "dense": LAPACK ``syevr`` of the active block for its lowest 8 eigenpairs only (the whole
        spectrum if they are all zero modes); "shift-invert": ARPACK ``eigsh`` in shift-invert
        mode about sigma = -1e-6 k_N on the active block, with one sparse LU factorization of
        H + 1e-6 I, a fixed start vector (reproducible results, ARPACK's own random start
        depends on the call history) and k = 4 eigenpairs, doubled until a non-zero eigenvalue is
        among them; "auto": dense up to ``dense_max`` active coordinates, shift-invert above
        (tests/benchmarks/test_aqs_speed.py::test_bench_lambda_min compares the two).
    H : sparse matrix, optional
        The Hessian of this state (computed if omitted).
    return_vector : bool
        Also return the eigenvector (3N,) (zero on inactive coordinates).
    dense_max : int
        Largest number of active coordinates solved densely by ``method="auto"``.
    geometry, dofs : optional
        :func:`thesis_repro.analysis.contacts.contact_geometry` and
        :func:`thesis_repro.analysis.contacts.active_dofs` of this state, if the caller has them.
    return_solver : bool
        Also return (last) the solve r -> (H_s + sigma I)^{-1} r of the shift-invert LU on the
        active block (None for the dense method), an approximate inverse of the Hessian that
        :func:`rigidity` can refine instead of factoring H again.

    Returns
    -------
    float
        lambda_min [force/d] (k_N for Hooke), alone when neither flag is set.
    ndarray (3N,)
        The unit eigenvector [dimensionless], only with ``return_vector``.
    callable or None
        The shift-invert solve, only with ``return_solver`` (last).

    Raises
    ------
    RuntimeError
        If every eigenvalue found is a zero mode.
    """
    if method not in ("auto", "dense", "shift-invert"):
        raise ValueError(f"method must be 'auto', 'dense' or 'shift-invert', got {method!r}")
    check_packing(packing)
    if H is not None:
        check_matrix("H", H, (3 * packing.n, 3 * packing.n))
    if dofs is None:
        g = contact_geometry(packing, model) if geometry is None else geometry
        dofs = active_dofs(packing, model, geometry=g)
    if H is None:
        H = hessian(packing, model, geometry=geometry)
    Hs = H[dofs][:, dofs]
    m = len(dofs)
    solver = None
    if method == "auto":
        method = "dense" if m <= dense_max else "shift-invert"
    if method == "dense":
        Hd = Hs.toarray()
        with blas_threads(1):
            lam, phi = sla.eigh(Hd, subset_by_index=[0, min(7, m - 1)], driver="evr")
            if not np.any(np.abs(lam) > ZERO_MODE_THRESHOLD):
                lam, phi = np.linalg.eigh(Hd)
    else:
        shift = 1e-6
        A = (Hs + shift * sp.identity(m, format="csr")).tocsc()
        lu = splu_symmetric(A)
        solver = lu.solve
        op = spla.LinearOperator((m, m), matvec=lu.solve, dtype=float)
        v0 = np.random.default_rng(20141214).standard_normal(m)
        k = min(4, m - 2)
        while True:
            lam, phi = spla.eigsh(Hs, k=k, sigma=-shift, which="LM", OPinv=op, v0=v0)
            o = np.argsort(lam)
            lam, phi = lam[o], phi[:, o]
            if np.any(np.abs(lam) > ZERO_MODE_THRESHOLD) or k >= m - 2:
                break
            k = min(2 * k, m - 2)
    nz = np.flatnonzero(np.abs(lam) > ZERO_MODE_THRESHOLD)
    if nz.size == 0:
        raise RuntimeError("no non-zero eigenvalue found")
    a = nz[0]
    out = (float(lam[a]),)
    if return_vector:
        v = np.zeros(3 * packing.n)
        v[dofs] = phi[:, a]
        out += (v,)
    if return_solver:
        out += (solver,)
    return out[0] if len(out) == 1 else out


# --- jamming check -----------------------------------------------------------------------------

@dataclass
class JammingCheck:
    """Outcome of :func:`jamming_check`.

    Attributes
    ----------
    jammed : bool
        Whether every test passed.
    message : str or None
        None when jammed, else what is wrong and what to change.
    n : int
        Number of grains N.
    n_backbone : int
        Grains left after iterated rattler removal (App. D.1).
    n_contacts : int
        Touching pairs among them.
    z : float
        Backbone coordination 2 n_contacts / n_backbone.
    z_needed : float
        Isostatic (Maxwell) coordination on the backbone.
    contacts_needed : int
        Isostatic contact count on the backbone.
    frictional : bool
        Whether the frictional count was used.
    mean_force : float
        Mean normal force of the backbone contacts [k_N d^{3/2} Hertz, k_N d Hooke].
    force_floor : float
        Level below which forces are force-balance noise (100 F_Th)
        [k_N d^{3/2} Hertz, k_N d Hooke].
    extra_zero_modes : int or None
        Zero modes of M^{-1} J on the backbone beyond the two translations (None unless
        ``spectral``).
    """

    jammed: bool
    message: str | None
    n: int
    n_backbone: int
    n_contacts: int
    z: float
    z_needed: float
    contacts_needed: int
    frictional: bool
    mean_force: float
    force_floor: float
    extra_zero_modes: int | None = None


def jamming_check(packing, model=None, *, z_th: int = 2, tol: float | None = None,
                  spectral: bool = False, threshold: float = ZERO_MODE_THRESHOLD) -> JammingCheck:
    """Is the FB packing jammed (a rigid, force-bearing backbone)?  Three tests, in order:

    1. **backbone**: iterated rattler removal (App. D.1, Z_Th = ``z_th``) leaves grains.
    2. **isostatic count** (Maxwell): on the N' backbone grains with N_c contacts the
       constraints must cover the dof minus the two translations (App. A):
       frictionless (2 dof, 1 constraint per contact) N_c >= 2 N' - 2, i.e.
       Z >= Z_iso = 4 - 4/N'; frictional (3 dof, 2 constraints) 2 N_c >= 3 N' - 2, i.e.
       Z >= 3 - 2/N'.  Fewer contacts leave floppy modes (a hypostatic network).
    3. **force-bearing**: the mean normal force of the backbone contacts exceeds
       100 ``tol`` (F_Th): below jamming FIRE leaves residual overlaps whose forces are at the
       force-balance tolerance (xi_N ~ F_Th^{2/3} ~ 1e-10 d), not a stressed network (just
       above jamming, phi - phi_J = 1e-3, the forces are ~1e-5 k_N d^{3/2}).
    With ``spectral`` (dense, N <~ 1000) also 4. **zero modes**: M^{-1} J of ``model`` on the
    backbone dof has no zero mode (lambda t0^2/m <= ``threshold``) beyond the two
    translations.

    Parameters
    ----------
    packing : Packing at force balance
    model : ContactModel, optional
        Selects the frictional count when ``model.frictional`` (default: frictionless count
        and model, the preparation's); needed for ``spectral``.
    z_th : int
        Rattler threshold Z_Th (thesis 2).
    tol : float, optional
        Force-balance tolerance F_Th of the preparation [k_N d^{3/2} Hertz, k_N d Hooke]
        (default protocols.F_TH = 1e-14).
    spectral : bool
        Also count zero modes (cost: one dense eigen-decomposition of the backbone block).
    threshold : float
        Zero-mode threshold lambda t0^2/m (Sec. 3.3.2).

    Returns
    -------
    JammingCheck
    """
    from thesis_repro.kernel.integrate import F_TH
    from thesis_repro.analysis.rattlers import find_rattlers
    tol = F_TH if tol is None else float(tol)
    if not (math.isfinite(tol) and tol > 0):
        raise ValueError(f"tol must be finite and > 0, got {tol}")
    frictional = bool(model is not None and model.frictional)
    rat = find_rattlers(packing, z_th)
    back = ~rat.rattler
    nb = int(back.sum())
    pi, pj = touching_pairs(packing)
    ok = back[pi] & back[pj]
    nc = int(ok.sum())
    if frictional:
        need = max(math.ceil((3 * nb - 2) / 2), 0)
        z_need = 3.0 - 2.0 / nb if nb else 3.0
    else:
        need = max(2 * nb - 2, 0)
        z_need = 4.0 - 4.0 / nb if nb else 4.0
    z = 2.0 * nc / nb if nb else 0.0
    if nc:
        ca = contact_geometry(packing, ContactModel(normal=(model.normal if model is not None
                                                            else "hertz")))
        okc = back[ca.i] & back[ca.j]
        fmean = float(np.mean(ca.fn[okc])) if okc.any() else 0.0
    else:
        fmean = 0.0
    floor = 100.0 * tol
    head = f"packing (N = {packing.n}, phi = {packing.phi:.5f}) is not jammed: "
    fix = (". Compress to a higher phi (above the jamming point, phi_J ~ 0.84 for this "
           "mixture, lower and sample-dependent at small N)")
    count = (f"Z = {z:.3f} on the backbone vs Z_iso = {z_need:.3f} needed "
             f"({nc} contacts found, {need} needed on {nb} grains, "
             f"{'frictional' if frictional else 'frictionless'} count)")
    msg = None
    if nb == 0:
        msg = (head + f"iterated rattler removal (Z_Th = {z_th}, App. D.1) leaves no rigid "
               f"backbone ({pi.size} touching pairs, Z = 0 on the backbone vs Z_iso = "
               f"{z_need:.0f} needed); its rigidity is zero and the linear response is "
               "undefined" + fix)
    elif nc < need:
        msg = (head + f"the backbone is hypostatic, {count}: at least {need - nc} floppy "
               "mode(s) beyond the translations" + fix)
    elif fmean <= floor:
        msg = (head + f"the backbone carries no force (mean contact force {fmean:.2e} <= "
               f"100 F_Th = {floor:.1e}: residual overlaps of the relaxation, {count})" + fix)
    extra = None
    if spectral and msg is None:
        m_ = model if model is not None else ContactModel(normal="hertz")
        J = jacobian(packing, m_)
        keep = np.repeat(back, 3)
        if not m_.frictional:
            keep &= np.tile([True, True, False], packing.n)
        idx = np.flatnonzero(keep)
        mo = eigenmodes(J[idx][:, idx], packing.gmass.ravel()[idx], vectors=False,
                        check=False)
        extra = int(np.sum(np.real(mo.lam) <= threshold)) - 2
        if extra > 0:
            msg = (head + f"M^-1 J has {extra} zero mode(s) (lambda t0^2/m <= "
                   f"{threshold:.0e}) beyond the 2 translations on the {nb} backbone grains "
                   f"({count}): floppy modes" + fix)
    return JammingCheck(msg is None, msg, packing.n, nb, nc, z, z_need, need, frictional,
                        fmean, floor, extra)


def unjammed_message(packing, z_th: int = 2, model=None):
    """None for a jammed packing, else a message saying what is wrong and what to change
    (:func:`jamming_check` without the spectral test: no backbone after rattler removal,
    hypostatic backbone Z < Z_iso, or contact forces at the F_Th noise level).

    Parameters
    ----------
    packing : Packing
        Force-balanced state.
    z_th : int
        Rattler threshold Z_Th (App. D.1; thesis 2).
    model : ContactModel, optional
        Selects the frictional isostatic count (:func:`jamming_check`).

    Returns
    -------
    str or None
        The diagnosis, or None when the packing is jammed.
    """
    return jamming_check(packing, model, z_th=z_th).message


# --- everything for one packing -----------------------------------------------------------------

def linear_response(packing, model, *, provider=None, mass=None, keep=None,
                    threshold: float = ZERO_MODE_THRESHOLD, omega_c: float = OMEGA_C,
                    eigen: bool = True, thesis: bool = True, derivs=None) -> dict:
    """Ch. 3's linear response of one FB packing [G*]: G_A and G_NA by :func:`rigidity`
    (matrix "jacobian", stress sigma_xy of Eq. 3.16, pinned solve, centre-of-mass gauge), by
    the eigen-expansion of M^{-1} J (Eqs. 3.40, 3.55-3.56) and by the thesis's printed formula
    (both J~ variants, Eqs. 3.37-3.47; :mod:`thesis_repro.analysis.printed`).

    Parameters
    ----------
    packing : Packing
        Force-balanced state (positions [d]; not modified).
    model : ContactModel
        Contact law of the package.
    provider : module or namespace, optional
        Source of J, b, s, G_A (:func:`derivatives`; e.g. :mod:`thesis_repro.analysis.fd`).
    mass : (3N,) ndarray, optional
        Diagonal of M [m] (default ``packing.gmass``), for the centre-of-mass gauge and the
        eigen-expansion of M^{-1} J.
    keep : (3N,) bool, optional
        Dof to solve for (default: rows or columns of J with a nonzero entry).
    threshold : float
        Zero-mode threshold on lambda [1/t0^2] (Sec. 3.3.2).
    omega_c : float
        Region I / II boundary [1/t0] (Sec. 3.4.2).
    eigen : bool
        Also compute the eigen-expansion (Eqs. 3.40, 3.55-3.56).
    thesis : bool
        Also evaluate the printed formula (Eqs. 3.37-3.47) with both J~ variants.
    derivs : dict, optional
        :func:`derivatives` of this state, if the caller has it.

    Returns
    -------
    dict
        ``GA``, ``G_direct``, ``GNA_direct`` [G*], ``residual_direct`` [dimensionless],
        ``u_direct`` (3N,) [d]; with ``eigen`` ``G_eigen``, ``GNA_eigen``, ``GNA_I``,
        ``GNA_II`` [G*], ``u_eigen`` [d], ``n_excluded``, ``eig_residual``; with ``thesis``
        ``GA_thesis``, ``GNA_thesis_339``, ``GNA_thesis_C``, ``G_thesis_339``,
        ``G_thesis_C`` [G*].

    Raises
    ------
    ValueError
        If the packing is not jammed (no rigid backbone after rattler removal, a hypostatic
        backbone, or forces at the F_Th noise level; see :func:`jamming_check`).
    """
    check_packing(packing)
    check_model(model)
    msg = unjammed_message(packing, model=model)
    if msg is not None:
        raise ValueError(msg)
    d = derivatives(packing, model, provider) if derivs is None else derivs
    if mass is None:
        mass = packing.gmass.ravel()
    out = {"GA": d["GA"]}
    terms = LinearTerms(d["J"], d["b"], d["s"], d["GA"], None, "jacobian", "xy")
    if keep is None:
        a = abs(d["J"])
        keep = (np.asarray(a.sum(axis=1)).ravel() > 0) | (np.asarray(a.sum(axis=0)).ravel() > 0)
    r = rigidity(packing, model, terms=terms, mass=mass, dofs=np.flatnonzero(keep),
                 singular="raise")
    out.update(GNA_direct=r.G_NA, residual_direct=r.residual, u_direct=r.u)
    out["G_direct"] = r.G
    if eigen:
        er = nonaffine_eigen(d["J"], d["b"], d["s"], mass=mass, threshold=threshold,
                             omega_c=omega_c)
        out.update(GNA_eigen=er.G_NA, GNA_I=er.G_I, GNA_II=er.G_II, u_eigen=er.u,
                   n_excluded=er.n_excluded, eig_residual=er.eig_residual)
        out["G_eigen"] = d["GA"] + er.G_NA
    if thesis:
        from thesis_repro.analysis.printed import thesis_affine, thesis_nonaffine
        out["GA_thesis"] = thesis_affine(d["JN"], packing)
        for v in ("3.39", "C"):
            tr_, _ = thesis_nonaffine(d["J"], d["JN"], packing, variant=v, mass=None,
                                      threshold=threshold, omega_c=omega_c)
            key = "339" if v == "3.39" else "C"
            out[f"GNA_thesis_{key}"] = tr_.G_NA
            out[f"G_thesis_{key}"] = out["GA_thesis"] + tr_.G_NA
    return out
