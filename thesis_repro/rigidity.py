"""Linear-response rigidity G = G_A + G_NA (Sec. 3.3.2, App. C; SPEC §3).

Three routes to the non-affine part, compared against each other and against simulation:

* **direct linear response** (:func:`nonaffine_direct`): after an affine step Delta gamma the
  generalized force is F~ = b Delta gamma (b = dF~/dgamma of the affine step, xi_T untouched);
  relaxing by a non-affine displacement u Delta gamma changes it by -J u Delta gamma, so the FB
  condition (3.33) is J u = b.  Solved with a sparse LU on the zero-mode complement: the dof of
  grains without contacts and rows/columns of J that vanish identically are removed, the two
  translations are pinned (x, y of one grain), and the translation part of u is projected out.
  Then G_NA = (d sigma_xy/dq) . u.
* **eigen-expansion of J** (:func:`nonaffine_eigen`): u = sum'_n R_n <L_n|M^{-1} b> / lambda_n
  over modes with lambda t0^2/m > 1e-12 (Eq. 3.40 with J itself), split into Regions I and II at
  omega_c t0 = 1e-2 (Eqs. 3.55-3.56).
* **the thesis's formula as printed** (:func:`thesis_nonaffine`): the modified matrix J~ of
  Eqs. (3.38)-(3.39) (or of App. C, Eqs. C.8-C.10, which keep the off-diagonal blocks), the
  vector Xi of Eq. (3.37) built from the normal Jacobian J_N, Theta of Eq. (3.47), and
  G_NA = -(1/L^2) sum'_n <L~_n|Xi><Theta|R~_n>/lambda~_n (Eq. 3.46).

:func:`simulated_rigidity` is the numerical experiment of Eq. (3.18): step strain
Delta gamma = 1e-6 and relaxation to |F~| < F_Th.  The relaxation uses FIRE with tangential
history (``relax(..., method="fire")``): the thesis's damped dynamics needs more than 2e6 steps
after a 1e-6 step at N = 64 (measured for the kernel, COMMON notes), FIRE ~1e3-1e5 iterations;
both stop at the same FB criterion, and the linear response does not depend on the path as long
as no contact opens or closes and there is no slip (mu = infinity).

Units: rigidity in G* = k_N d^{1/2} (Hertz), lengths in d, t0 = m = 1.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .geometry import pair_separation
from .guards import check_finite, check_matrix, check_model, check_packing
from .modes import ZERO_MODE_THRESHOLD, UnjammedWarning, eigenmodes
from .rattlers import touching_pairs

#: Region I / II boundary omega_c t0 (Sec. 3.4.2)
OMEGA_C = 1e-2


# --- derivatives at the FB state --------------------------------------------------------------

def _provider(provider):
    if provider is None:
        from . import matrices as provider  # noqa: PLW0621  (lazy: built in parallel)
    return provider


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


def derivatives(packing, model, provider=None, *, normal_part: bool = True) -> dict:
    """Everything the linear response needs at the FB state.

    Parameters
    ----------
    packing : Packing at force balance
    model : ContactModel
    provider : module or namespace, optional
        Supplies ``jacobian``, ``affine_force_derivative``, ``stress_gradient``,
        ``affine_stress_derivative`` (default :mod:`thesis_repro.matrices`).
    normal_part : bool
        Also return J_N, the Jacobian of the normal forces alone (model without friction),
        needed by the thesis's Xi (Eq. 3.37) and printed G_A (Eq. 3.42).

    Returns
    -------
    dict with ``J`` (csr 3N x 3N), ``JN`` (csr or None), ``b`` = dF~/dgamma (3N,),
    ``s`` = d sigma_xy/dq (3N,), ``GA`` = d sigma_xy/dgamma of the affine step [G*].
    """
    pr = _provider(provider)
    n3 = 3 * packing.n
    if hasattr(pr, "linear_response_terms"):     # one pass over the contacts
        t = pr.linear_response_terms(packing, model)
        J, b, s, GA = _as_csr(t["J"], n3), t["b"], t["s"], float(t["GA"])
    else:
        J = _as_csr(pr.jacobian(packing, model), n3)
        b = pr.affine_force_derivative(packing, model)
        s = pr.stress_gradient(packing, model)
        GA = float(pr.affine_stress_derivative(packing, model))
    JN = _as_csr(pr.jacobian(packing, model.frictionless()), n3) if normal_part else None
    b = np.asarray(b, dtype=np.float64).ravel()
    s = np.asarray(s, dtype=np.float64).ravel()
    if b.shape != (n3,) or s.shape != (n3,):
        raise ValueError("affine_force_derivative and stress_gradient must return 3N values")
    return {"J": J, "JN": JN, "b": b, "s": s, "GA": GA}


# --- direct linear response -------------------------------------------------------------------

@dataclass
class DirectResult:
    """G_NA [G*]; u = dq/dgamma non-affine (3N,) with the translation removed; residual
    ||J u - b|| / ||b|| on the kept dof; kept : (3N,) mask of the dof solved for."""

    G_NA: float
    u: np.ndarray
    residual: float
    kept: np.ndarray
    pinned: tuple = field(default=())


def _translation_project(u, kept, mass):
    """Remove the (mass-weighted when ``mass`` given) mean x and y displacement of kept grains."""
    u = u.copy()
    for a in (0, 1):
        idx = np.flatnonzero(kept[a::3]) * 3 + a
        if idx.size:
            w = np.ones(idx.size) if mass is None else mass[idx]
            u[idx] -= np.sum(w * u[idx]) / np.sum(w)
    return u


def _lu_solve(A, rhs, rcond):
    """x with A x = rhs by SuperLU.

    First SuperLU's symmetric mode (minimum-degree ordering of A^T + A, diagonal pivots
    preferred with threshold 0.1): J has a symmetric sparsity pattern (every contact couples
    i and j both ways) and is symmetric positive semi-definite at xi_T = 0, where this mode
    needs ~2x less fill than COLAMD at N = 1024 and ~2.5x less at N = 16384 (1.1 s instead of
    3.7 s there, measured).  If that factorisation fails or leaves a relative residual above
    ``rcond`` (a pivot too small for a strongly non-symmetric J), it falls back to COLAMD with
    partial pivoting.  Raises RuntimeError when A is exactly singular.
    """
    nr = np.linalg.norm(rhs)
    try:
        lu = spla.splu(A, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.1,
                       options={"SymmetricMode": True})
        x = lu.solve(rhs)
        if np.all(np.isfinite(x)) and np.linalg.norm(A @ x - rhs) <= rcond * max(nr, 1e-300):
            return x
    except RuntimeError:
        pass
    return spla.splu(A, permc_spec="COLAMD").solve(rhs)


def nonaffine_direct(J, b, s, *, keep=None, mass=None, pin: bool = True,
                     rcond: float = 1e-8) -> DirectResult:
    """Solve J u = b (Eq. 3.33 as force balance after the affine step) with a sparse LU.

    Parameters
    ----------
    J : (3N, 3N) sparse or dense
        Jacobian [G*].
    b : (3N,) array
        dF~/dgamma of the affine step [G*  d].
    s : (3N,) array
        d sigma_xy / dq [G* / d].
    keep : (3N,) bool, optional
        Dof to solve for (e.g. non-rattlers).  Default: every dof whose row or column of J has a
        nonzero entry (grains without contacts and the rotations of a frictionless packing drop
        out).  The removed dof get u = 0.
    mass : (3N,) array, optional
        Weights of the translation projection (centre-of-mass frame, as in the M-weighted
        eigen-expansion); None: plain mean.
    pin : bool
        Remove x and y of the first kept grain (the translational zero modes, App. A).
    rcond : float
        Maximum accepted relative residual ||J u - b||/||b||; above it a ValueError says that the
        kept block is singular (floppy modes beyond translations: pass ``keep`` without rattlers).

    Returns
    -------
    DirectResult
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
    keep = np.asarray(keep, bool).copy()
    if keep.shape != (n3,):
        raise ValueError(f"keep must have {n3} entries")
    solve = keep.copy()
    pinned = ()
    if pin:
        grains = np.flatnonzero(keep[0::3] & keep[1::3])
        if grains.size == 0:
            raise ValueError("no grain with x and y kept; nothing to pin")
        g = int(grains[0])
        solve[3 * g] = solve[3 * g + 1] = False
        pinned = (3 * g, 3 * g + 1)
    idx = np.flatnonzero(solve)
    A = J[idx][:, idx].tocsc()
    rhs = b[idx]
    try:
        x = _lu_solve(A, rhs, rcond)
    except RuntimeError as exc:  # exactly singular
        raise ValueError(f"the kept block of J is singular ({exc}): floppy modes beyond the "
                         "translations — remove rattler dof via `keep`, or the packing is not "
                         "jammed (rigidity.jamming_check; compress to a higher phi)") from None
    u = np.zeros(n3)
    u[idx] = x
    kidx = np.flatnonzero(keep)
    nb = np.linalg.norm(b[kidx])
    # u vanishes outside the kept dof, so (J u)[kept] is the kept block times u[kept]
    res = float(np.linalg.norm((J @ u)[kidx] - b[kidx]) / nb) if nb > 0 else 0.0
    if not np.all(np.isfinite(u)) or res > rcond:
        raise ValueError(f"direct solve failed: relative residual {res:.3e} > rcond {rcond:.1e} "
                         "(floppy modes beyond the translations: remove rattler dof via `keep`)")
    u = _translation_project(u, keep, None if mass is None else np.asarray(mass).ravel())
    return DirectResult(float(s @ u), u, res, keep, pinned)


# --- eigen-expansion --------------------------------------------------------------------------

@dataclass
class EigenResult:
    """G_NA and its Region I/II parts [G*]; u (3N,); per-mode contributions c_n with lambda_n;
    n_excluded : modes dropped by the zero-mode threshold; method, residual of the eigensolver."""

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

    ``modes`` comes from :func:`thesis_repro.modes.eigenmodes` (of M^{-1}K with the same
    ``mass``, or of K with ``mass=None``).  Modes with Re lambda <= ``threshold`` are excluded;
    Region I is Re lambda < omega_c^2.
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
    [Eq. 3.40 with J; Eqs. 3.55-3.56 for the Region I/II split at ``omega_c``]."""
    if modes is None:
        modes = eigenmodes(J, mass)
    return expansion(modes, np.asarray(b, float).ravel(), np.asarray(s, float).ravel(),
                     mass=mass, threshold=threshold, omega_c=omega_c)


# --- the thesis's formula as printed ------------------------------------------------------------

def _pair_geometry(packing):
    pi, pj = touching_pairs(packing)
    _, ry, _ = pair_separation(packing.q, pi, pj, packing.L, packing.gamma)
    return pi, pj, ry


def thesis_jtilde(J, n: int, variant: str = "3.39"):
    """Modified Jacobian J~ (dense copy).

    ``variant="3.39"``: Eqs. (3.38)-(3.39) as printed — J~_ii^{l zeta} = -J_ii^{l zeta} and,
    for i != j, J~_ij^{zeta l} = -J_ij^{zeta l} (zeta = x, y).
    ``variant="C"``: Eqs. (C.8)-(C.10) — only the diagonal J~_ii^{l zeta} flipped; C.10 restates
    C.9 through J_ji^{zeta l} = -J_ij^{zeta l}, so the off-diagonal blocks are unchanged.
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
    """
    pi, pj, ry = _pair_geometry(packing)
    xi = np.zeros(3 * packing.n)
    for a in range(3):
        # i = pi, j = pj: J_N[j, i] block, r_ij^y = ry ; i = pj, j = pi: r_ji^y = -ry
        np.add.at(xi, 3 * pi + a, _pair_block_entries(JN, pj, pi, a, 0) * ry)
        np.add.at(xi, 3 * pj + a, -_pair_block_entries(JN, pi, pj, a, 0) * ry)
    return xi


def thesis_theta(Jt, packing) -> np.ndarray:
    """<Theta| of Eq. (3.47): Theta_i^alpha = sum_{j != i} r_ij^y J~_ji^{x alpha} (3N,)."""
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

    Returns
    -------
    EigenResult (u is the mode sum of Eq. 3.40), and the vectors (Xi, Theta) as a dict.
    """
    n = packing.n
    Jt = thesis_jtilde(J, n, variant)
    Xi = thesis_xi(JN, packing)
    Th = thesis_theta(Jt, packing)
    md = eigenmodes(Jt, mass)
    res = expansion(md, Xi, Th, mass=mass, threshold=threshold, omega_c=omega_c,
                    prefactor=-1.0 / packing.L ** 2)
    return res, {"Xi": Xi, "Theta": Th, "Jtilde": Jt, "modes": md}


# --- jamming check -----------------------------------------------------------------------------

@dataclass
class JammingCheck:
    """Outcome of :func:`jamming_check`.

    jammed : bool; message : None when jammed, else what is wrong and what to change.
    n_backbone : grains left after iterated rattler removal (App. D.1); n_contacts : touching
    pairs among them; z : 2 n_contacts / n_backbone; z_needed, contacts_needed : the
    isostatic (Maxwell) count on the backbone; frictional : which count was used;
    mean_force : mean normal force of the backbone contacts [k_N d^{3/2}]; force_floor : the
    level below which forces are force-balance noise; extra_zero_modes : zero modes of
    M^{-1} J on the backbone beyond the two translations (None unless ``spectral``).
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
        Force-balance tolerance F_Th of the preparation (default protocols.F_TH = 1e-14).
    spectral : bool
        Also count zero modes (cost: one dense eigen-decomposition of the backbone block).
    threshold : float
        Zero-mode threshold lambda t0^2/m (Sec. 3.3.2).

    Returns
    -------
    JammingCheck
    """
    from .protocols import F_TH
    from .rattlers import find_rattlers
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
        from .matrices import contact_arrays
        from .model import ContactModel
        ca = contact_arrays(packing, ContactModel(normal=(model.normal if model is not None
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
        from . import matrices as mx
        from .model import ContactModel
        m_ = model if model is not None else ContactModel(normal="hertz")
        J = mx.jacobian(packing, m_)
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
    hypostatic backbone Z < Z_iso, or contact forces at the F_Th noise level)."""
    return jamming_check(packing, model, z_th=z_th).message


# --- simulation (Eq. 3.18) --------------------------------------------------------------------

@dataclass
class SimResult:
    """G = (sigma(FB at Delta gamma) - sigma(FB at 0)) / Delta gamma [G*] (Eq. 3.18);
    u_na = non-affine displacement per unit strain (3N,), Eqs. (3.12)-(3.13); u_aff = affine
    displacement per unit strain (3N,); status of the relaxation; G_A_step = stress change of the
    affine step alone / Delta gamma."""

    G: float
    G_A_step: float
    sigma0: float
    sigma1: float
    dgamma: float
    u_na: np.ndarray
    u_aff: np.ndarray
    iterations: int
    residual: float
    contacts_changed: int


def simulated_rigidity(packing, model, dgamma: float = 1e-6, *, tol: float | None = None,
                       method: str = "fire", max_iter: int = 5_000_000,
                       fire_params=None) -> SimResult:
    """Step strain and relaxation to F_Th (Sec. 3.2, Eqs. 3.10-3.13, 3.16-3.18).

    Parameters
    ----------
    packing : Packing at force balance (not modified)
    model : ContactModel
    dgamma : float
        Delta gamma (thesis 1e-6), nonzero and |dgamma| <= 1e-2.
    tol : float
        F_Th (default :data:`thesis_repro.protocols.F_TH`).
    method : {"fire", "damped"}
        Relaxation (default FIRE with history; see the module docstring).
    max_iter : int
        Iteration cap of the relaxation (raises NotConvergedError when hit).
    fire_params : FireParams, optional
        FIRE constants (default: the thesis's); a smaller ``dt_max`` is needed for stiff
        tangential springs (k_T/k_N >~ 50), where FIRE with dt_max = 0.1 t0 diverges.

    Warns
    -----
    UnjammedWarning
        If the packing is not jammed (:func:`unjammed_message`): G is then relaxation noise.
    """
    from .protocols import F_TH, relax, shear_stress, step_strain
    dgamma = float(dgamma)
    if not (math.isfinite(dgamma) and 0 < abs(dgamma) <= 1e-2):
        raise ValueError(f"dgamma must satisfy 0 < |dgamma| <= 1e-2, got {dgamma}")
    tol = F_TH if tol is None else tol
    msg = unjammed_message(packing, model=model)
    if msg is not None:
        import warnings
        warnings.warn(msg + "; the simulated G is relaxation noise at the F_Th level",
                      UnjammedWarning, stacklevel=2)
    p0 = packing.copy()
    s0 = shear_stress(p0, model)
    pi0, pj0 = touching_pairs(p0)
    p1 = packing.copy()
    step_strain(p1, dgamma)
    sA = shear_stress(p1, model)
    kw = {"max_iter": max_iter} if method == "fire" else {"max_steps": max_iter}
    if fire_params is not None and method == "fire":
        kw["params"] = fire_params
    st = relax(p1, model, tol, method=method, **kw)
    s1 = shear_stress(p1, model)
    pi1, pj1 = touching_pairs(p1)
    k0 = set(zip(pi0.tolist(), pj0.tolist()))
    k1 = set(zip(pi1.tolist(), pj1.tolist()))
    u_aff = np.zeros((packing.n, 3))
    u_aff[:, 0] = packing.q[:, 1]
    u_na = ((p1.q - packing.q) / dgamma - u_aff).ravel()
    return SimResult((s1 - s0) / dgamma, (sA - s0) / dgamma, s0, s1, dgamma, u_na,
                     u_aff.ravel(), st.iterations, st.residual, len(k0 ^ k1))


# --- everything for one packing -----------------------------------------------------------------

def linear_response(packing, model, *, provider=None, mass=None, keep=None,
                    threshold: float = ZERO_MODE_THRESHOLD, omega_c: float = OMEGA_C,
                    eigen: bool = True, thesis: bool = True, derivs=None) -> dict:
    """G_A, G_NA by the direct solve, by the eigen-expansion of M^{-1}J and by the thesis's
    printed formula (both J~ variants), for one FB packing [G*].

    Returns a dict of floats (and the vectors ``u_direct``, ``u_eigen``) — see the keys.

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
    dr = nonaffine_direct(d["J"], d["b"], d["s"], keep=keep, mass=mass)
    out.update(GNA_direct=dr.G_NA, residual_direct=dr.residual, u_direct=dr.u)
    out["G_direct"] = d["GA"] + dr.G_NA
    if eigen:
        er = nonaffine_eigen(d["J"], d["b"], d["s"], mass=mass, threshold=threshold,
                             omega_c=omega_c)
        out.update(GNA_eigen=er.G_NA, GNA_I=er.G_I, GNA_II=er.G_II, u_eigen=er.u,
                   n_excluded=er.n_excluded, eig_residual=er.eig_residual)
        out["G_eigen"] = d["GA"] + er.G_NA
    if thesis:
        out["GA_thesis"] = thesis_affine(d["JN"], packing)
        for v in ("3.39", "C"):
            tr_, _ = thesis_nonaffine(d["J"], d["JN"], packing, variant=v, mass=None,
                                      threshold=threshold, omega_c=omega_c)
            key = "339" if v == "3.39" else "C"
            out[f"GNA_thesis_{key}"] = tr_.G_NA
            out[f"G_thesis_{key}"] = out["GA_thesis"] + tr_.G_NA
    return out
