"""Eigenmodes of the Jacobian, density of states and participation measures (Sec. 3.3.1, 3.4.1,
App. D; SPEC §3).

Conventions
-----------
* Frequencies are those of the linearised equation of motion d^2 q/dt^2 = -M^{-1} J q (footnote 1
  of Sec. 3.2): omega_n = sqrt(lambda_n) with lambda_n the eigenvalues of M^{-1} J,
  M = diag(m_i, m_i, 4 I_i / d_i^2).  Passing ``mass=None`` decomposes the unweighted J instead
  (the literal Eqs. 3.23-3.24).
* Right and left eigenvectors are biorthonormal, <L_m|R_n> = delta_mn (SPEC §3: the thesis's
  extra unit-norm condition on L cannot hold together with it in general).  For
  M^{-1} J R = lambda R and L^T M^{-1} J = lambda L^T one has, when J is symmetric, R = M^{-1/2} v
  and L = M^{1/2} v with v the orthonormal eigenvectors of M^{-1/2} J M^{-1/2}.
* Modes with lambda t0^2 / m <= 1e-12 are zero modes (translations, rattlers) and are excluded
  from the DOS and from mode sums (Sec. 3.3.2).  Internal units t0 = m = 1.
* DOS bins (Sec. 3.4.1): omega^(s+1) = omega^(s) + 2^s Delta omega, omega^(0) = 0,
  Delta omega t0 = 8.67e-18, 60 bins, so omega^(s) = (2^s - 1) Delta omega and the last edge is
  omega t0 = 9.996.  D(omega) of Eq. (3.25) is normalised by the total number 3N of modes (excluded
  modes included in the count), so its integral is the fraction of modes kept.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from thesis_repro.kernel.guards import check_edges, check_finite, check_masses, check_matrix

#: zero-mode threshold lambda t0^2/m (Sec. 3.3.2)
ZERO_MODE_THRESHOLD = 1e-12
#: Delta omega t0 of the logarithmic bins (Sec. 3.4.1)
DELTA_OMEGA = 8.67e-18
#: number of logarithmic bins N_log (Sec. 3.4.1)
N_LOG = 60


def _dense(J):
    if sp.issparse(J):
        return J.toarray()
    J = np.asarray(J, dtype=np.float64)
    if J.ndim != 2 or J.shape[0] != J.shape[1]:
        raise ValueError(f"J must be a square matrix, got shape {J.shape}")
    return J


def _check_mass(mass, n):
    if mass is None:
        return None
    m = np.asarray(mass, dtype=np.float64).ravel()
    if m.shape != (n,):
        raise ValueError(f"mass must have {n} entries (one per degree of freedom), got {m.shape}")
    return check_masses("mass", m)


def mass_vector(packing) -> np.ndarray:
    """Diagonal of M in the order (x0, y0, l0, x1, ...): (m_i, m_i, 4 I_i/d_i^2) [m].

    Parameters
    ----------
    packing : Packing
        State whose masses and moments of inertia are read.

    Returns
    -------
    (3N,) ndarray
        Generalized masses [m].
    """
    return packing.gmass.ravel().copy()


def asymmetry(J) -> float:
    """max |J - J^T| / max |J| (0 for an exactly symmetric matrix; dimensionless).

    Parameters
    ----------
    J : (n, n) ndarray or scipy.sparse matrix
        Matrix to measure (any units).

    Returns
    -------
    float
        Relative asymmetry [dimensionless].
    """
    if sp.issparse(J):
        J = sp.csr_matrix(J)
        D = (J - J.T).tocsr()
        den = abs(J).max()
        num = abs(D).max() if D.nnz else 0.0
    else:
        J = np.asarray(J)
        den = np.max(np.abs(J))
        num = np.max(np.abs(J - J.T))
    return float(num / den) if den > 0 else 0.0


@dataclass
class Modes:
    """Eigen-decomposition of M^{-1} J (or J when ``mass`` is None).

    Attributes
    ----------
    lam : ndarray (3N,)
        Eigenvalues sorted by real part [k_N d^{1/2} / m = t0^-2 with M; k_N d^{1/2} without].
        Real when J was symmetric, complex otherwise.
    R, L : ndarray (3N, 3N) or None
        Right and left eigenvectors as columns, biorthonormal: L^H R = I [units fixed by that
        normalisation].
    method : str
        ``"eigh"`` (symmetric to round-off) or ``"eig"``.
    asymmetry : float
        max |J - J^T| / max |J| of the input.
    residual : float
        max_n ||J R_n - lambda_n M R_n|| / (||J||_1 ||R_n||) (right-eigen residual).
    max_imag : float
        max |Im lambda_n| (0 for eigh).
    mass : ndarray (3N,) or None
        Diagonal of M [m]; None when J itself was decomposed.
    """

    lam: np.ndarray
    R: np.ndarray | None
    L: np.ndarray | None
    method: str
    asymmetry: float
    residual: float
    max_imag: float
    mass: np.ndarray | None

    @property
    def omega(self) -> np.ndarray:
        """omega_n = sqrt(Re lambda_n) [1/t0]; NaN for Re lambda_n < 0."""
        lr = np.real(self.lam)
        with np.errstate(invalid="ignore"):
            return np.where(lr >= 0, np.sqrt(np.abs(lr)), np.nan)

    def included(self, threshold: float = ZERO_MODE_THRESHOLD) -> np.ndarray:
        """Mask of modes with Re lambda t0^2/m > ``threshold`` (the sum' of Eq. 3.40).

        Parameters
        ----------
        threshold : float
            Zero-mode threshold on Re lambda [1/t0^2 with M; k_N d^{1/2} without] (default 1e-12).

        Returns
        -------
        (3N,) bool ndarray
        """
        return np.real(self.lam) > threshold

    def unit_right(self) -> np.ndarray:
        """Right eigenvectors normalised to <R_n|R_n> = 1 (for psi and p_n, Eqs. 3.51, D.1).

        Returns
        -------
        (3N, 3N) ndarray
            Columns of unit Euclidean norm [dimensionless].

        Raises
        ------
        ValueError
            If the eigenvectors were not computed.
        """
        if self.R is None:
            raise ValueError("eigenvectors were not computed (vectors=False)")
        return self.R / np.linalg.norm(self.R, axis=0)


def _sparse_or_none(J, density: float = 0.1):
    """CSR copy of J when it is sparse (a scipy.sparse input, or a dense array with at most
    ``density`` n^2 nonzeros, as every Jacobian of a packing is); None for a full matrix."""
    if sp.issparse(J):
        return sp.csr_matrix(J, dtype=np.float64)
    if np.count_nonzero(J) <= density * J.size:
        return sp.csr_matrix(J)
    return None


def _scaled_dense(S, A, s, symmetrize: bool) -> np.ndarray:
    """Fresh dense (s_i s_j A_ij), symmetrised (A + A^T)/2 first when asked; built from the
    sparse copy S when there is one (no dense transposes or temporaries of the full size)."""
    if S is not None:
        B = 0.5 * (S + S.T) if symmetrize else S
        if s is not None:
            D = sp.diags(s)
            B = D @ B @ D
        return B.toarray(order="F")      # LAPACK's layout: overwrite_a then copies nothing
    B = A + A.T if symmetrize else A.copy()
    if symmetrize:
        B *= 0.5
    if s is not None:
        B *= s[:, None]
        B *= s[None, :]
    return B


def _residual(S, A, R, lam, m, chunk: int = 512) -> float:
    """max_n ||J R_n - lambda_n M R_n|| / (||J||_1 ||R_n||), in column chunks (no n x n
    temporaries); J R with the sparse copy S when there is one (O(nnz n) instead of O(n^3))."""
    n = R.shape[0]
    if S is not None:
        Jn = float(abs(S).sum(axis=0).max()) if S.nnz else 0.0
    else:
        Jn = float(np.linalg.norm(A, 1))   # >= ||J||_2 for symmetric J
    if Jn == 0.0 or R.shape[1] == 0:
        return 0.0
    mm = np.ones(n) if m is None else m
    out = 0.0
    for c0 in range(0, R.shape[1], chunk):
        Rc = R[:, c0:c0 + chunk]
        E = S @ Rc if S is not None else A @ Rc
        E -= (mm[:, None] * Rc) * lam[None, c0:c0 + chunk]
        out = max(out, float(np.max(np.linalg.norm(E, axis=0) / np.linalg.norm(Rc, axis=0))))
    return out / Jn


def eigenmodes(J, mass=None, *, symmetric: bool | None = None, sym_tol: float = 1e-12,
               vectors: bool = True, check: bool = True, left: bool = True) -> Modes:
    """Eigenvalues and biorthonormal right/left eigenvectors of M^{-1} J (Eqs. 3.23-3.24).

    Parameters
    ----------
    J : (3N, 3N) array or scipy.sparse matrix
        Jacobian J = -dF~/dq (Eq. 3.20) [k_N d^{1/2}].
    mass : (3N,) array, optional
        Diagonal of M [m] (:func:`mass_vector`); None decomposes J itself.
    symmetric : bool, optional
        Force ``eigh`` (True) or ``eig`` (False); default: ``eigh`` when
        :func:`asymmetry` (J) <= ``sym_tol``.
    sym_tol : float
        Relative asymmetry accepted as round-off [dimensionless] (default 1e-12).
    vectors : bool
        Compute eigenvectors (needed for psi, p_n, mode sums).
    check : bool
        Compute the residual max_n ||J R_n - lambda_n M R_n|| / (||J|| ||R_n||).
    left : bool
        Also return the left eigenvectors L (default; mode sums need them).  ``False`` leaves
        ``L = None`` (the DOS, psi and p_n need only R): for ``eig`` LAPACK then skips them.

    Returns
    -------
    Modes

    Notes
    -----
    Both solvers work on the standard problem of the similar matrix
    C = M^{-1/2} J M^{-1/2} (one LAPACK call, ``overwrite_a``, no finite check of a matrix
    built here): ``eigh`` (dsyevd) of (C + C^T)/2 gives R = M^{-1/2} V, L = M^{1/2} V;
    ``eig`` (dgeev) of C gives R = M^{-1/2} v_R, L = M^{1/2} v_L, biorthonormalised (the
    generalized dggev on (J, M) costs ~2-3x more for the same eigenpairs).  A sparse J (or a
    dense one with <= 10 % nonzeros) is kept sparse for the asymmetry, the scaling and the
    residual, which then cost O(nnz n) instead of O(n^3).
    """
    A = _dense(J) if not sp.issparse(J) else None
    shape = J.shape if A is None else A.shape
    if len(shape) != 2 or shape[0] != shape[1]:
        raise ValueError(f"J must be a square matrix, got shape {shape}")
    check_matrix("J", J if A is None else A)     # LAPACK below runs with check_finite=False
    n = shape[0]
    m = _check_mass(mass, n)
    if not (sym_tol >= 0 and math.isfinite(sym_tol)):
        raise ValueError(f"sym_tol must be finite and >= 0, got {sym_tol}")
    S = _sparse_or_none(J if A is None else A)
    if S is None and A is None:
        A = _dense(J)
    asym = asymmetry(S if S is not None else A)
    use_eigh = (asym <= sym_tol) if symmetric is None else bool(symmetric)
    s = None if m is None else 1.0 / np.sqrt(m)
    C = _scaled_dense(S, A, s, symmetrize=use_eigh)
    R = Lv = None
    if use_eigh:
        if vectors:
            lam, V = sla.eigh(C, overwrite_a=True, check_finite=False, driver="evd")
            del C
            R = V
            if s is not None:
                R *= s[:, None]                  # in place: R = M^{-1/2} V
            if left:
                Lv = R * m[:, None] if m is not None else R.copy()   # M^{1/2} V
        else:
            lam = sla.eigh(C, eigvals_only=True, overwrite_a=True, check_finite=False,
                           driver="evd")
        method = "eigh"
        max_imag = 0.0
    else:
        if vectors:
            if left:
                lam, vl, vr = sla.eig(C, left=True, right=True, overwrite_a=True,
                                      check_finite=False)
            else:
                lam, vr = sla.eig(C, left=False, right=True, overwrite_a=True,
                                  check_finite=False)
                vl = None
        else:
            lam = sla.eigvals(C, overwrite_a=True, check_finite=False)
        del C
        order = np.lexsort((np.imag(lam), np.real(lam)))
        lam = lam[order]
        if vectors:
            R = vr[:, order]
            if s is not None:
                R *= s[:, None]                  # R = M^{-1/2} v_R
            if vl is not None:
                Lv = vl[:, order]
                if s is not None:
                    Lv /= s[:, None]             # L = M^{1/2} v_L; scale L^H R = 1
                Lv = _biorthonormalise(Lv, R, lam)
        max_imag = float(np.max(np.abs(np.imag(lam)))) if lam.size else 0.0
        if max_imag == 0.0:
            lam = np.real(lam)
            if vectors:
                R = np.real(R)
                Lv = None if Lv is None else np.real(Lv)
        method = "eig"
    res = float("nan")
    if vectors and check:
        res = _residual(S, A, R, lam, m)
    return Modes(lam, R, Lv, method, asym, res, max_imag, m)


def _biorthonormalise(Lv, R, lam, cluster_tol: float = 1e-9):
    """Scale left vectors so that L^H R = I, also inside clusters of (nearly) degenerate
    eigenvalues (|lambda_a - lambda_b| <= cluster_tol max|lambda|), where LAPACK's left and
    right vectors need not be mutually orthogonal: L_c <- L_c (L_c^H R_c)^{-H}."""
    Lv = Lv.astype(np.result_type(Lv, R), copy=True)
    scale = float(np.max(np.abs(lam))) if lam.size else 0.0
    tol = cluster_tol * max(scale, 1e-300)
    k = 0
    n = lam.size
    while k < n:
        e = k + 1
        while e < n and abs(lam[e] - lam[e - 1]) <= tol:
            e += 1
        sl = slice(k, e)
        G = Lv[:, sl].conj().T @ R[:, sl]
        try:
            Ginv = np.linalg.inv(G)
        except np.linalg.LinAlgError:
            raise ValueError(f"eigenvalues {k}..{e - 1} are defective (<L|R> singular); the "
                             "biorthonormal expansion does not exist") from None
        Lv[:, sl] = Lv[:, sl] @ Ginv.conj().T
        k = e
    return Lv


# --- DOS on the thesis's logarithmic bins ----------------------------------------------------

def log_bin_edges(n_bins: int = N_LOG, d_omega: float = DELTA_OMEGA) -> np.ndarray:
    """Edges omega^(s) = (2^s - 1) Delta omega, s = 0..n_bins (Sec. 3.4.1) [1/t0].

    Parameters
    ----------
    n_bins : int
        Number of bins N_log (thesis: 60).
    d_omega : float
        Width Delta omega of the first bin [1/t0] (thesis: 8.67e-18).

    Returns
    -------
    (n_bins + 1,) ndarray
        Bin edges [1/t0].
    """
    if not isinstance(n_bins, (int, np.integer)) or n_bins < 1 or n_bins > 1000:
        raise ValueError(f"n_bins must be an integer in [1, 1000], got {n_bins!r}")
    if not (math.isfinite(d_omega) and d_omega > 0):
        raise ValueError(f"d_omega must be finite and > 0, got {d_omega}")
    s = np.arange(n_bins + 1, dtype=np.float64)
    return (np.exp2(s) - 1.0) * d_omega


def bin_centers(edges: np.ndarray) -> np.ndarray:
    """Geometric centres sqrt(omega^(s) omega^(s+1)) (arithmetic for the first bin from 0).

    Parameters
    ----------
    edges : (n + 1,) ndarray
        Bin edges [1/t0].

    Returns
    -------
    (n,) ndarray
        Bin centres [1/t0].
    """
    lo, hi = edges[:-1], edges[1:]
    return np.where(lo > 0, np.sqrt(lo * np.where(lo > 0, hi, 1.0)), 0.5 * hi)


def _collect(omegas):
    if isinstance(omegas, np.ndarray) and omegas.ndim == 1:
        return [omegas]
    return [np.asarray(o, dtype=np.float64).ravel() for o in omegas]


def density_of_states(omegas, n_modes, edges=None):
    """D(omega) of Eq. (3.25) on the log bins, averaged over samples.

    Parameters
    ----------
    omegas : 1-D array or list of 1-D arrays
        Frequencies of the *included* modes of each sample [1/t0] (excluded modes left out).
    n_modes : int or list of int
        Total number of modes 3N of each sample (the normalisation; SPEC §3).
    edges : array, optional
        Bin edges (default :func:`log_bin_edges`).

    Returns
    -------
    D : ndarray (n_bins,)
        Density [t0]: sum over samples of counts / (sum over samples of 3N * bin width).
    """
    edges = log_bin_edges() if edges is None else check_edges(edges)
    om = _collect(omegas)
    nm = np.broadcast_to(np.asarray(n_modes), (len(om),))
    if np.any(nm <= 0):
        raise ValueError("n_modes must be > 0")
    counts = np.zeros(edges.size - 1)
    for o in om:
        o = o[np.isfinite(o)]
        counts += np.histogram(o, bins=edges)[0]
    return counts / (float(np.sum(nm)) * np.diff(edges))


def binned_average(omegas, values, edges=None) -> np.ndarray:
    """Conditional average sum_n v_n delta(omega - omega_n) / sum_n delta(omega - omega_n)
    on the log bins (Eqs. 3.53-3.54, D.2); 0 in empty bins, as in the thesis.

    Parameters
    ----------
    omegas : 1-D array or list of 1-D arrays
        Frequencies of the included modes of each sample [1/t0].
    values : 1-D array or list of 1-D arrays
        The per-mode quantity v_n (psi^T, psi^R, p_n; dimensionless), same shapes as ``omegas``.
    edges : array, optional
        Bin edges [1/t0] (default :func:`log_bin_edges`).

    Returns
    -------
    (n_bins,) ndarray
        Average of v in each bin (units of ``values``).
    """
    edges = log_bin_edges() if edges is None else check_edges(edges)
    om = _collect(omegas)
    va = _collect(values)
    if len(om) != len(va) or any(a.shape != b.shape for a, b in zip(om, va)):
        raise ValueError("omegas and values must have matching shapes per sample")
    num = np.zeros(edges.size - 1)
    den = np.zeros(edges.size - 1)
    for o, v in zip(om, va):
        ok = np.isfinite(o)
        num += np.histogram(o[ok], bins=edges, weights=v[ok])[0]
        den += np.histogram(o[ok], bins=edges)[0]
    return np.divide(num, den, out=np.zeros_like(num), where=den > 0)


def participation_fractions(R) -> tuple[np.ndarray, np.ndarray]:
    """psi_n^T and psi_n^R of Eqs. (3.51)-(3.52) from right eigenvectors (columns, order
    x0, y0, l0, ...), each normalised to unit norm first (dimensionless).

    Parameters
    ----------
    R : (3N, M) ndarray
        Right eigenvectors as columns.

    Returns
    -------
    psi_t, psi_r : (M,) ndarrays
        Translational and rotational fractions [dimensionless], psi_t + psi_r = 1.
    """
    R = check_finite("R", np.asarray(R))
    if R.ndim != 2 or R.shape[0] % 3:
        raise ValueError(f"R must have 3N rows, got shape {R.shape}")
    w = np.abs(R) ** 2
    w = w / np.sum(w, axis=0)
    psi_r = np.sum(w[2::3], axis=0)
    psi_t = np.sum(w[0::3], axis=0) + np.sum(w[1::3], axis=0)
    return psi_t, psi_r


def participation_ratio(R) -> np.ndarray:
    """p_n = (sum_i |R_n,i|^2)^2 / (N sum_i |R_n,i|^4) of Eq. (D.1), |R_n,i| the 3-vector norm
    of grain i's block (1/N for a mode on one grain, ~1 for an extended mode).

    Parameters
    ----------
    R : (3N, M) ndarray
        Right eigenvectors as columns.

    Returns
    -------
    (M,) ndarray
        Participation ratios [dimensionless].
    """
    R = check_finite("R", np.asarray(R))
    if R.ndim != 2 or R.shape[0] % 3:
        raise ValueError(f"R must have 3N rows, got shape {R.shape}")
    n = R.shape[0] // 3
    a2 = (np.abs(R) ** 2).reshape(n, 3, -1).sum(axis=1)
    return np.sum(a2, axis=0) ** 2 / (n * np.sum(a2 ** 2, axis=0))


@dataclass
class Spectrum:
    """Per-sample spectral summary used by the chapter (plain arrays).

    Attributes
    ----------
    omega : (3N,) ndarray
        Frequencies of all modes [1/t0] (NaN where Re lambda < 0).
    lam : (3N,) ndarray
        Eigenvalues of M^{-1} J [1/t0^2].
    included : (3N,) bool ndarray
        Modes with lambda t0^2/m > 1e-12 (the sum' of Eq. 3.40).
    psi_t, psi_r : (3N,) ndarrays
        Participation fractions of Eqs. (3.51)-(3.52) [dimensionless].
    p : (3N,) ndarray
        Participation ratio of Eq. (D.1) [dimensionless].
    residual, asymmetry : float
        Eigen-residual and relative asymmetry of J (see :func:`eigenmodes`) [dimensionless].
    method : str
        ``"eigh"`` or ``"eig"``.
    max_imag : float
        max |Im lambda_n| [1/t0^2].
    """

    omega: np.ndarray
    lam: np.ndarray
    included: np.ndarray
    psi_t: np.ndarray
    psi_r: np.ndarray
    p: np.ndarray
    residual: float
    asymmetry: float
    method: str
    max_imag: float


class UnjammedWarning(RuntimeWarning):
    """The packing is not jammed: no force-bearing backbone, or floppy modes beyond the two
    translations (and the rattlers' dof).  Its DOS and rigidity are then not those of a solid."""


def _participation(R, keep=None):
    """psi^T, psi^R (Eqs. 3.51-3.52) and p_n (Eq. D.1) of the columns of R from one pass over
    |R|^2 (no normalised copy of R: all three are invariant under column scaling).  ``keep``:
    the rows of R are these dof of the 3N (the others are zero)."""
    w = np.abs(R) ** 2 if np.iscomplexobj(R) else np.square(R)
    if keep is not None:
        full = np.zeros((keep.size, w.shape[1]))
        full[keep] = w
        w = full
    n = w.shape[0] // 3
    col = np.sum(w, axis=0)
    a2 = w.reshape(n, 3, -1).sum(axis=1)              # |R_n,i|^2 per grain
    psi_r = np.sum(w[2::3], axis=0) / col
    psi_t = (np.sum(w[0::3], axis=0) + np.sum(w[1::3], axis=0)) / col
    p = col ** 2 / (n * np.sum(a2 ** 2, axis=0))
    return psi_t, psi_r, p


def spectrum(J, mass, *, threshold: float = ZERO_MODE_THRESHOLD, sym_tol: float = 1e-12,
             keep=None, keep_vectors: bool = False, expected_zero_modes: int | None = None):
    """Eigen-decomposition of M^{-1}J plus psi^T, psi^R and p_n for every mode.

    Parameters
    ----------
    J : (3N, 3N) ndarray or scipy.sparse matrix
        Jacobian J = -dF~/dq (Eq. 3.20) [k_N d^{1/2}].
    mass : (3N,) ndarray
        Diagonal of M [m] (:func:`mass_vector`).
    threshold : float
        Zero-mode threshold on lambda [1/t0^2] (default 1e-12, Sec. 3.4.1).
    sym_tol : float
        Relative asymmetry accepted as round-off [dimensionless] (see :func:`eigenmodes`).
    keep : (3N,) bool, optional
        Decompose only the block of these dof (rattlers removed, or the 2N translational dof
        of a frictionless packing); psi and p_n are evaluated on the eigenvectors embedded back
        into the 3N dof (zeros elsewhere), so p_n keeps the 1/N scale of Eq. (D.1).
    keep_vectors : bool
        Also return the :class:`Modes` (with left vectors).
    expected_zero_modes : int, optional
        Number of zero modes (lambda t0^2/m <= ``threshold``) a jammed packing has in the
        decomposed block: 2 (the translations, App. A) once the rattlers are removed with
        ``keep``.  When given and more zero modes are found, an :class:`UnjammedWarning` says
        how many extra (floppy) modes there are and what to change.

    Returns
    -------
    Spectrum, and the :class:`Modes` when ``keep_vectors`` (else None).

    Warns
    -----
    UnjammedWarning
        More zero modes than ``expected_zero_modes`` (see above).

    Notes
    -----
    Cost: one LAPACK call (dsyevd / dgeev) on the mass-scaled matrix; the left vectors are not
    formed unless ``keep_vectors`` (the DOS, psi and p_n need only R); the residual uses the
    sparse J (O(nnz n)); psi and p_n come from one pass over |R|^2.
    """
    n_full = J.shape[0]
    if keep is not None:
        keep = np.asarray(keep, bool)
        if keep.shape != (n_full,):
            raise ValueError(f"keep must have {n_full} entries")
        idx = np.flatnonzero(keep)
        if sp.issparse(J):
            J = sp.csr_matrix(J)[idx][:, idx]
        else:
            J = _dense(J)[np.ix_(idx, idx)]
        mass = np.asarray(mass).ravel()[keep]
    mo = eigenmodes(J, mass, sym_tol=sym_tol, left=keep_vectors)
    psi_t, psi_r, p = _participation(mo.R, keep)
    inc = mo.included(threshold)
    if expected_zero_modes is not None:
        extra = int(np.sum(~inc)) - int(expected_zero_modes)
        if extra > 0:
            import warnings
            warnings.warn(
                f"the packing is not jammed: M^-1 J has {extra} zero mode(s) "
                f"(lambda t0^2/m <= {threshold:.0e}) beyond the {expected_zero_modes} expected "
                f"(translations, rattlers removed): floppy modes, no rigid backbone. Compress "
                f"to a higher phi (or remove the rattlers' dof with `keep`)",
                UnjammedWarning, stacklevel=2)
    out = Spectrum(mo.omega, np.real(mo.lam), inc, psi_t, psi_r, p,
                   mo.residual, mo.asymmetry, mo.method, mo.max_imag)
    return out, (mo if keep_vectors else None)


# --- mode sums of the linear response (Eqs. 3.40, 3.46, 3.55-3.56, 4.47) ---------------------

#: Region I / II boundary omega_c t0 (Sec. 3.4.2)
OMEGA_C = 1e-2


@dataclass
class EigenResult:
    """Result of the mode sum of the non-affine rigidity (Eqs. 3.40, 3.46, 3.55-3.56).

    Attributes
    ----------
    G_NA : float
        Non-affine rigidity, the sum' over all included modes [G*].
    G_I, G_II : float
        Its Region I (Re lambda < omega_c^2) and Region II parts [G*] (Eqs. 3.55-3.56).
    u : ndarray (3N,)
        Non-affine displacement rate u = dq/dgamma of the mode sum (Eq. 3.40) [d].
    lam : ndarray (3N,)
        Eigenvalues lambda_n [1/t0^2 with M; k_N d^{1/2} without].
    contrib : ndarray (3N,)
        Per-mode contribution c_n to G_NA [G*] (zero on the excluded modes).
    n_excluded : int
        Number of modes dropped by the zero-mode threshold.
    method : str
        Eigensolver used, ``"eigh"`` or ``"eig"``.
    eig_residual : float
        Right-eigen residual of the decomposition [dimensionless] (:class:`Modes`).
    """

    G_NA: float
    G_I: float
    G_II: float
    u: np.ndarray
    lam: np.ndarray
    contrib: np.ndarray
    n_excluded: int
    method: str
    eig_residual: float


def expansion(modes, b, s, *, mass=None, threshold: float = ZERO_MODE_THRESHOLD,
              omega_c: float = OMEGA_C, prefactor: float = 1.0) -> EigenResult:
    """Mode sum u = sum'_n R_n <L_n|M^{-1} b>/lambda_n and G_NA = prefactor sum'_n
    (s . R_n) <L_n|M^{-1} b>/lambda_n (Eqs. 3.40, 3.46, 3.55-3.56).

    ``modes`` comes from :func:`thesis_repro.analysis.modes.eigenmodes` (of M^{-1}K with the same
    ``mass``, or of K with ``mass=None``).  Modes with Re lambda <= ``threshold`` are excluded;
    Region I is Re lambda < omega_c^2.

    Parameters
    ----------
    modes : Modes
        Eigen-decomposition with left and right eigenvectors (:func:`eigenmodes`).
    b : ndarray (3N,)
        Affine force derivative dF~/dgamma (or the thesis's Xi, Eq. 3.37) [force].
    s : ndarray (3N,)
        Stress gradient d sigma / dq (or Theta, Eq. 3.47) [force/d^2].
    mass : ndarray (3N,), optional
        Diagonal of M [m], the same as used for ``modes``; None when ``modes`` is of K itself.
    threshold : float
        Zero-mode threshold on Re lambda [1/t0^2 with M; k_N d^{1/2} without] (default 1e-12,
        Sec. 3.3.2); modes at or below it are left out of the sum'.
    omega_c : float
        Region I / II boundary omega_c [1/t0] (default 1e-2, Sec. 3.4.2): Region I is
        Re lambda < omega_c^2.
    prefactor : float
        Factor of the sum of G_NA (1, or -1/L^2 for Eq. 3.46 with Theta) [dimensionless or
        1/d^2].

    Returns
    -------
    EigenResult
        G_NA and its Region I/II parts [G*], u [d] and the per-mode contributions.
    """
    check_finite("b", b)
    check_finite("s", s)
    lam = modes.lam
    inc = np.real(lam) > threshold
    bb = b if mass is None else b / np.asarray(mass).ravel()
    a = np.zeros(lam.shape, dtype=np.result_type(lam, modes.L))
    a[inc] = (modes.L[:, inc].conj().T @ bb) / lam[inc]
    proj = s @ modes.R
    c = prefactor * proj * a
    u = modes.R @ a          # a = 0 on the excluded modes (no copy of R[:, inc])
    reg1 = inc & (np.real(lam) < omega_c ** 2)
    reg2 = inc & ~reg1
    tot = np.sum(c[inc])
    return EigenResult(float(np.real(tot)), float(np.real(np.sum(c[reg1]))),
                       float(np.real(np.sum(c[reg2]))), np.real(u), lam, np.real(c),
                       int((~inc).sum()), modes.method, modes.residual)


def nonaffine_eigen(J, b, s, *, mass=None, threshold: float = ZERO_MODE_THRESHOLD,
                    omega_c: float = OMEGA_C, modes=None) -> EigenResult:
    """G_NA by the eigen-expansion of M^{-1} J (``mass`` given) or J (``mass=None``)
    [Eq. 3.40 with J; Eqs. 3.55-3.56 for the Region I/II split at ``omega_c``].

    Parameters
    ----------
    J : (3N, 3N) array or scipy.sparse matrix
        Jacobian J = -dF~/dq (Eq. 3.20) or Hessian (Eq. 4.20) [k_N d^{1/2}].
    b : ndarray (3N,)
        Affine force derivative dF~/dgamma [force].
    s : ndarray (3N,)
        Stress gradient d sigma / dq [force/d^2].
    mass : ndarray (3N,), optional
        Diagonal of M [m] (:func:`mass_vector`); None decomposes J itself.
    threshold : float
        Zero-mode threshold on Re lambda [1/t0^2 with M; k_N d^{1/2} without] (default 1e-12,
        Sec. 3.3.2); modes at or below it are left out of the sum'.
    omega_c : float
        Region I / II boundary omega_c [1/t0] (default 1e-2, Sec. 3.4.2): Region I is
        Re lambda < omega_c^2.
    modes : Modes, optional
        A decomposition of the same J and ``mass`` already at hand (else computed).

    Returns
    -------
    EigenResult
        G_NA and its Region I/II parts [G*], u [d] and the per-mode contributions.
    """
    if modes is None:
        modes = eigenmodes(J, mass)
    return expansion(modes, np.asarray(b, float).ravel(), np.asarray(s, float).ravel(),
                     mass=mass, threshold=threshold, omega_c=omega_c)
