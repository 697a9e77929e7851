"""Chapter 4 analysis: finite-strain rigidity g = g_A + g_NA (Eqs. 4.42–4.50), the theory stress
sigma_th (Eq. 4.51), the smallest non-zero Hessian eigenvalue lambda_min, and Err of Eq. (F.1).

Stress is the symmetrized shear stress of Eq. (4.15) / (J.1),

    sigma = -(1 / 2 L^2) sum_{i<j} (f_ij^x r_ij^y + f_ij^y r_ij^x)   [k_N for Hooke, k_N d^{1/2}
    for Hertz: force / length in 2D],

and g = d sigma / d gamma along the force-balanced path (Eq. 4.16–4.17).  The linear response is
computed *directly* (the reading of SPEC §3): an affine step Delta gamma (x_i += Delta gamma y_i,
offset += Delta gamma L, xi_T frozen) leaves the force Delta gamma |b> with |b> = dF~/dgamma of the
affine step; the relaxation u then solves M u = |b> Delta gamma with M the Hessian (the thesis,
Eq. 4.37 with |Xi> = -|b>) or the exact kernel Jacobian, and

    g = g_A + g_NA,   g_A = d sigma/d gamma |_affine (Eq. 4.43 / 4.49),
                      g_NA = <s| M^{-1} |b> = sum_n' <s|Phi_n><Phi_n|b> / lambda_n (Eq. 4.47),

with <s| = d sigma / dq the stress gradient (the <Theta| of Eq. 4.48 up to the factor -L^2) and
the primed sum excluding lambda_n <= 1e-12 k_N (Sec. 4.3.2).  With ``matrix="hessian"`` the affine
force derivative is the thesis's |Xi> (normal part H_N only, Eq. 4.38: "H_T does not affect |Xi>")
and the stress gradient uses the Hessian blocks; with ``matrix="jacobian"`` all derivatives are the
exact ones of the force kernel (history terms included).

Printed-formula notes: Eq. (4.43) prints H_N^{yy} in the second term where the derivation (J.11)
gives H^{yx}; (J.9) drops the terms f_ij^y (affine change of r^x) = f^y r^y, which do *not* vanish
at force balance (they are -L^2 sigma_yy).  The implementation keeps them (``g_A`` below is the
exact affine derivative); the tests compare with finite differences of the simulated stress.
"""
from __future__ import annotations

import ctypes
from contextlib import contextmanager
from functools import lru_cache

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .geometry import image_separation_exact
from .hessian import assemble, pair_blocks, pair_geometry
from .integrate import evaluate_forces
from .model import ContactModel

#: Modes with lambda <= this [k_N] are excluded from the eigen-expansion (Sec. 4.3.2).
LAMBDA_ZERO = 1e-12

__all__ = ["LAMBDA_ZERO", "affine_force_derivative", "stress_gradient", "affine_rigidity",
           "active_dofs", "rigidity", "sigma_theory", "lambda_min", "err_f1", "stress",
           "contact_keys"]


@lru_cache(maxsize=1)
def _openblas_handles():
    """(set, get) function pairs of every OpenBLAS loaded in this process (Linux; else [])."""
    out = []
    try:
        with open("/proc/self/maps") as fh:
            paths = {w for line in fh for w in line.split() if "openblas" in w and ".so" in w}
    except OSError:
        return out
    for path in sorted(paths):
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for suffix in ("64_", "", "_64"):
            for pre in ("scipy_openblas", "openblas"):
                s, g = f"{pre}_set_num_threads{suffix}", f"{pre}_get_num_threads{suffix}"
                if hasattr(lib, s) and hasattr(lib, g):
                    out.append((getattr(lib, s), getattr(lib, g)))
    return out


@contextmanager
def blas_threads(n: int = 1):
    """Temporarily limit OpenBLAS threads (dense eigh of a 384 x 384 matrix is ~7x faster on one
    thread than on two shared cores here).  Best effort: a no-op where OpenBLAS is not found."""
    import scipy.linalg  # noqa: F401  (make sure scipy's OpenBLAS is loaded too)
    hs = _openblas_handles()
    old = [g() for _, g in hs]
    for s_, _ in hs:
        s_(int(n))
    try:
        yield
    finally:
        for (s_, _), o in zip(hs, old):
            s_(int(o))


def _pair_force(model, g):
    """Pair force f_ij on i (P, 2) with the stored history (as the kernel computes it)."""
    nx, ny = g["nx"], g["ny"]
    xn = g["xn"]
    fn = model.kn * (xn * np.sqrt(xn) if model.normal == "hertz" else xn)
    f = np.stack([fn * nx, fn * ny], axis=1)
    if model.frictional:
        xi = g["xi"]
        if model.projection:
            xin = xi[:, 0] * nx + xi[:, 1] * ny
            xi = xi - xin[:, None] * np.stack([nx, ny], axis=1)
        f = f - model.kt * xi
    return f


def stress(packing, model: ContactModel) -> float:
    """Symmetrized shear stress of Eq. (4.15) at the current state (no history update)."""
    _, obs = evaluate_forces(packing, model, v=np.zeros_like(packing.v), update=False)
    return obs["sigma_sym"]


def _blocks(packing, model, matrix, geom=None):
    if matrix not in ("hessian", "jacobian"):
        raise ValueError(f"matrix must be 'hessian' or 'jacobian', got {matrix!r}")
    g, A, b, c, s = pair_blocks(packing, model, kind=matrix, geom=geom)
    if matrix == "hessian":
        # Eq. (4.38): only the normal part H_N enters |Xi>
        _, An, _, _, _ = pair_blocks(packing, model.frictionless() if model.frictional else model,
                                     kind="hessian", geom=g)
        aff = (An, np.zeros_like(b), np.zeros_like(c))
    else:
        _, Aa, _, ca, _ = pair_blocks(packing, model, kind="affine", geom=g)
        aff = (Aa, np.zeros_like(b), ca)
    return g, (A, b, c, s), aff


def affine_force_derivative(packing, model: ContactModel, *, matrix: str = "jacobian",
                            _cache=None) -> np.ndarray:
    """|b> = dF~/dgamma of the affine step with xi_T frozen, shape (3N,) [k_N d].

    ``matrix="hessian"`` returns the thesis's -|Xi> (Eq. 4.38, normal part only).
    """
    g, _, (Aa, _, ca) = _blocks(packing, model, matrix) if _cache is None else _cache
    dr = np.stack([g["ry"], np.zeros_like(g["ry"])], axis=1)      # affine d r_ij / d gamma
    df = np.einsum("pab,pb->pa", Aa, dr)
    dt = np.einsum("pa,pa->p", ca, dr)
    n = packing.n
    out = np.zeros((n, 3))
    np.add.at(out[:, 0], g["i"], df[:, 0])
    np.add.at(out[:, 1], g["i"], df[:, 1])
    np.add.at(out[:, 0], g["j"], -df[:, 0])
    np.add.at(out[:, 1], g["j"], -df[:, 1])
    np.add.at(out[:, 2], g["i"], dt)
    np.add.at(out[:, 2], g["j"], dt)
    return out.ravel()


def stress_gradient(packing, model: ContactModel, *, matrix: str = "jacobian",
                    _cache=None) -> np.ndarray:
    """<s| = d sigma / dq (Eq. 4.15) for a displacement that advances xi_T, shape (3N,)."""
    g, (A, b, c, s), _ = _blocks(packing, model, matrix) if _cache is None else _cache
    L2 = packing.L ** 2
    f = _pair_force(model, g)
    w = np.stack([g["ry"], g["rx"]], axis=1)
    gr = -(np.einsum("pab,pa->pb", A, w) + f[:, ::-1]) / (2 * L2)
    gl = -np.einsum("pa,pa->p", w, b) / (2 * L2)
    n = packing.n
    out = np.zeros((n, 3))
    for a in range(2):
        np.add.at(out[:, a], g["i"], gr[:, a])
        np.add.at(out[:, a], g["j"], -gr[:, a])
    np.add.at(out[:, 2], g["i"], gl)
    np.add.at(out[:, 2], g["j"], gl)
    return out.ravel()


def affine_rigidity(packing, model: ContactModel, *, matrix: str = "jacobian",
                    _cache=None) -> float:
    """g_A = d sigma / d gamma of the affine step with xi_T frozen (Eq. 4.43 / 4.49) [k_N]."""
    g, _, (Aa, _, _) = _blocks(packing, model, matrix) if _cache is None else _cache
    L2 = packing.L ** 2
    f = _pair_force(model, g)
    w = np.stack([g["ry"], g["rx"]], axis=1)
    dr = np.stack([g["ry"], np.zeros_like(g["ry"])], axis=1)
    df = np.einsum("pab,pb->pa", Aa, dr)
    # d(f^x r^y + f^y r^x) = df . w + f^y d r^x  with d r^x / d gamma = r^y
    return float(-np.sum(np.einsum("pa,pa->p", df, w) + f[:, 1] * g["ry"]) / (2 * L2))


def active_dofs(packing, model: ContactModel, geom=None) -> np.ndarray:
    """Flat indices of the generalized coordinates that carry stiffness.

    Grains without any contact (rattlers of zero coordination) are dropped with all their
    coordinates; for a frictionless model (kt = 0) every l-coordinate is dropped.
    """
    g = pair_geometry(packing, model) if geom is None else geom
    z = np.bincount(np.concatenate([g["i"], g["j"]]), minlength=packing.n)
    grains = np.flatnonzero(z > 0)
    comps = (0, 1, 2) if model.frictional else (0, 1)
    return np.sort((3 * grains[:, None] + np.array(comps)[None, :]).ravel())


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
    """
    return spla.splu(M.tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.1,
                     options=dict(SymmetricMode=True))


class PinnedFactor:
    """Sparse LU (SuperLU, minimum-degree ordering of M^T + M) of the active block of M with the
    translation pinned, as an approximate inverse on the whole active block.

    ``solve(r)`` returns u with u[pin] = 0 and M_kk u_k = r_k; for a right-hand side orthogonal
    to the translations (every force-like vector: sum_i F_i = 0) this solves the whole active
    system, since the pinned rows are then implied by the others.
    """

    def __init__(self, Mk, dofs, pin, keep):
        self.dofs, self.pin, self.keep = dofs, pin, keep
        self.lu = splu_symmetric(Mk)

    def solve(self, r):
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


def _solve_pinned(M, b, dofs, *, Ms=None, approx=None, want_factor=False):
    """Solve M u = b on ``dofs`` with the translation fixed by pinning x, y of the first grain.

    ``Ms`` is M[dofs][:, dofs] if the caller has it.  ``approx`` (optional) is an approximate
    inverse of Ms, refined iteratively (:func:`_refine`) to the residual a direct solve reaches;
    if it does not get there, Ms is factored (SuperLU) as without it.  With ``want_factor`` the
    :class:`PinnedFactor` used (or None) is returned as a third value.
    """
    pin, keep = _pinned(dofs)
    if Ms is None:
        Ms = M[dofs][:, dofs].tocsr()
    bs = b[dofs]
    u, fac = None, None
    if approx is not None:
        u, _ = _refine(Ms, bs, approx, pin)
        if u is not None:
            u = _gauge(u, dofs, pin)
    if u is None:
        # SuperLU with the minimum-degree ordering of M^T + M (the sparsity pattern of both the
        # Hessian and the kernel Jacobian is symmetric): ~1.4x faster than the default COLAMD here
        try:
            fac = PinnedFactor(Ms[keep][:, keep].tocsc(), dofs, pin, keep)
            u = fac.solve(bs)
        except RuntimeError:          # exactly singular
            u = np.full(len(dofs), np.nan)
    res = np.linalg.norm(Ms @ u - bs) / max(np.linalg.norm(bs), 1e-300)
    if not np.all(np.isfinite(u)) or res > 1e-8:
        # singular beyond translations (e.g. a floppy grain): least squares on the dense block
        u = np.linalg.lstsq(Ms.toarray(), bs, rcond=None)[0]
        res = np.linalg.norm(Ms @ u - bs) / max(np.linalg.norm(bs), 1e-300)
        fac = None
    out = np.zeros(M.shape[0])
    out[dofs] = u
    if want_factor:
        return out, float(res), fac
    return out, float(res)


def _gauge(u, dofs, pin):
    """Remove the rigid translation that makes u vanish at the pinned x, y coordinates."""
    u = u.copy()
    comp = dofs % 3
    for p_ in pin:
        a = comp[p_]
        u[comp == a] -= u[p_]
    return u


def rigidity(packing, model: ContactModel, *, matrix: str = "hessian", method: str = "solve",
             return_parts: bool = False, geom=None, approx=None, _cache=None, _matrix=None):
    """Theory rigidity g = g_A + g_NA at the current (force-balanced) state [k_N].

    Parameters
    ----------
    matrix : {"hessian", "jacobian"}
        "hessian": the thesis's analysis (Eqs. 4.37–4.48 with the Hessian of Eq. 4.20);
        "jacobian": the exact derivative of the force kernel (history terms included).
    method : {"solve", "eig"}
        "solve": sparse solve of M u = |b> on the active coordinates with the translation
        pinned; "eig": the eigen-expansion of Eq. (4.47) with dense ``eigh`` (Hessian only),
        excluding lambda_n <= 1e-12 k_N.
    return_parts : bool
        Also return a dict with g_A, g_NA, the relaxation rate |dq/dgamma> (3N,), the
        solver's relative residual, the assembled matrix ``matrix`` (sparse 3N x 3N: the Hessian
        or the kernel Jacobian, for reuse by the caller) and the active coordinates ``dofs``.
    geom : dict, optional
        :func:`thesis_repro.hessian.pair_geometry` of this state (computed if omitted).
    approx : callable, optional
        ``method="solve"`` only: an approximate inverse r -> u of the active block of the
        matrix (e.g. the LU of H + sigma I from :func:`lambda_min`, or of the Jacobian of a
        nearby state), refined iteratively to the residual of a direct solve instead of a new
        factorization (see :func:`_refine`); ignored (a fresh LU) when the refinement does not
        converge.  Same g to round-off.

    Returns
    -------
    g : float, or (g, parts)
        ``parts`` also holds ``factor``, the :class:`PinnedFactor` of the solve (None when the
        approximate inverse sufficed or the dense fallback was used).
    """
    if method not in ("solve", "eig"):
        raise ValueError(f"method must be 'solve' or 'eig', got {method!r}")
    if method == "eig" and matrix != "hessian":
        raise ValueError("method='eig' uses the symmetric eigenproblem: needs matrix='hessian'")
    cache = _blocks(packing, model, matrix, geom) if _cache is None else _cache
    g, blocks, _ = cache
    n = packing.n
    M = assemble(n, g["i"], g["j"], *blocks) if _matrix is None else _matrix
    b = affine_force_derivative(packing, model, matrix=matrix, _cache=cache)
    s = stress_gradient(packing, model, matrix=matrix, _cache=cache)
    gA = affine_rigidity(packing, model, matrix=matrix, _cache=cache)
    dofs = active_dofs(packing, model, geom=g)
    fac = None
    if method == "solve":
        u, res, fac = _solve_pinned(M, b, dofs, approx=approx, want_factor=True)
    else:
        Md = M[dofs][:, dofs].toarray()
        with blas_threads(1):
            lam, phi = np.linalg.eigh(0.5 * (Md + Md.T))
        keep = lam > LAMBDA_ZERO
        coef = (phi[:, keep].T @ b[dofs]) / lam[keep]
        u = np.zeros(3 * n)
        u[dofs] = phi[:, keep] @ coef
        res = float(np.linalg.norm(Md @ u[dofs] - b[dofs]) / max(np.linalg.norm(b), 1e-300))
    gNA = float(s @ u)
    gt = gA + gNA
    if return_parts:
        return gt, dict(g_A=gA, g_NA=gNA, dqdgamma=u, residual=res, matrix=M, dofs=dofs,
                        factor=fac)
    return gt


def sigma_theory(sigma_prev: float, g_prev: float, dgamma: float) -> float:
    """sigma_th(gamma + Delta gamma) = sigma(gamma) + g(gamma) Delta gamma (Eq. 4.51)."""
    return float(sigma_prev + g_prev * dgamma)


def lambda_min(packing, model: ContactModel, *, method: str = "auto", H=None,
               return_vector: bool = False, dense_max: int = 300, geom=None, dofs=None,
               return_solver: bool = False):
    """Smallest non-zero eigenvalue of the Hessian (Eq. 4.33) [k_N].

    Zero modes (|lambda| <= 1e-12 k_N: translations, rattlers) are excluded; negative eigenvalues
    beyond that threshold are *returned* (they flag a saddle).

    Parameters
    ----------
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
    geom, dofs : optional
        :func:`thesis_repro.hessian.pair_geometry` and :func:`active_dofs` of this state, if the
        caller has them.
    return_solver : bool
        Also return (last) the solve r -> (H_s + sigma I)^{-1} r of the shift-invert LU on the
        active block (None for the dense method), an approximate inverse of the Hessian that
        :func:`rigidity` can refine instead of factoring H again.
    """
    if method not in ("auto", "dense", "shift-invert"):
        raise ValueError(f"method must be 'auto', 'dense' or 'shift-invert', got {method!r}")
    from .guards import check_matrix, check_packing
    check_packing(packing)
    if H is not None:
        check_matrix("H", H, (3 * packing.n, 3 * packing.n))
    if dofs is None:
        g = pair_geometry(packing, model) if geom is None else geom
        dofs = active_dofs(packing, model, geom=g)
    if H is None:
        from .hessian import hessian
        H = hessian(packing, model)
    Hs = H[dofs][:, dofs]
    m = len(dofs)
    solver = None
    if method == "auto":
        method = "dense" if m <= dense_max else "shift-invert"
    if method == "dense":
        Hd = Hs.toarray()
        with blas_threads(1):
            lam, phi = sla.eigh(Hd, subset_by_index=[0, min(7, m - 1)], driver="evr")
            if not np.any(np.abs(lam) > LAMBDA_ZERO):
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
            if np.any(np.abs(lam) > LAMBDA_ZERO) or k >= m - 2:
                break
            k = min(2 * k, m - 2)
    nz = np.flatnonzero(np.abs(lam) > LAMBDA_ZERO)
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


def err_f1(packing, model: ContactModel | None = None, geom=None) -> float:
    """max over touching contacts of |(xi_T . n) n| / |xi_T| (Eq. F.1), dimensionless.

    xi_T is the stored integrated tangential displacement; with ``projection=False`` it is the
    plain integral of Eq. (4.10)'s first term, with the projection it has already been projected
    at the last update (then Err measures round-off only).  Contacts with xi_T = 0 are skipped.
    """
    g = pair_geometry(packing, model) if geom is None else geom
    xi = g["xi"]
    nrm = np.hypot(xi[:, 0], xi[:, 1])
    ok = nrm > 0
    if not ok.any():
        return 0.0
    # the normal at the kernel's precision (boundary pairs summed error-free): the plain
    # separation's ulp(L)/|r| error would otherwise be measured as Err (~1.5e-15 at L ~ 9 d)
    rx, ry = image_separation_exact(packing.q, g["i"][ok], g["j"][ok], packing.L,
                                    packing.offset, g["rx"][ok])
    r = np.hypot(rx, ry)
    xin = np.abs(xi[ok, 0] * rx / r + xi[ok, 1] * ry / r)
    return float(np.max(xin / nrm[ok]))


def contact_keys(packing, geom=None) -> np.ndarray:
    """Sorted keys i N + j of the overlapping pairs (to count contacts created/broken)."""
    g = pair_geometry(packing) if geom is None else geom
    return np.sort(g["i"] * packing.n + g["j"])
