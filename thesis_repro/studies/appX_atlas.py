"""Speed against accuracy: measurements of every numerical knob (Appendix X).

Each ``knob_*`` function varies one setting of the pipeline on small packings and returns a
plain dict of arrays: the setting, the error of the quantity it controls (against a reference
computed with the most accurate setting, or against the linear-response theory), and the cost
(FIRE iterations, time steps, or wall time [s]).  The chapter ``chapters/appX_speed_accuracy.py``
plots them; nothing here plots or writes files.

Conventions: internal units d = m = k_N = 1 (Hertz: t0 = (m/k_N)^{1/2} d^{-1/4} = 1,
G* = k_N d^{1/2}); packings are the Chapter 3 frictionless FB snapshots with friction switched
on (theta = 0, xi_T = 0, Sec. 2.3.2).

Also :func:`tile_packing`, which replicates an FB packing periodically (an exact FB state of the
larger box, used to reach N = 16384 cheaply in tests/test_extremes.py).
"""
from __future__ import annotations

import math
import time

import numpy as np

from thesis_repro.analysis import matrices as mx
from thesis_repro.protocols.aqs import Event
from thesis_repro.studies.ch3_spectra import prep_relaxer, prepare_packings, with_friction
from thesis_repro.kernel.integrate import velocity_verlet
from thesis_repro.kernel.model import ContactModel, thesis_hertz
from thesis_repro.analysis.modes import eigenmodes
from thesis_repro.kernel.neighbors import Contacts
from thesis_repro.kernel.packing import Packing
from thesis_repro.protocols.prepare import (
    F_TH, compress, prepare, random_start, shear_stress, step_strain)
from thesis_repro.analysis.rattlers import find_rattlers
from thesis_repro.analysis.rigidity import (
    derivatives, linear_response, nonaffine_direct, nonaffine_eigen)
from thesis_repro.protocols.shear import simulated_rigidity

FREE = ContactModel(normal="hertz")


def tile_packing(p: Packing, reps: int) -> Packing:
    """Periodic ``reps x reps`` replica of an unsheared packing (N' = reps^2 N, L' = reps L).

    Every copy sees the same neighbours as the original (the original is periodic with period
    L), so a force-balanced packing stays force balanced to round-off of the shifted
    coordinates, and its linear response is that of the original: the non-affine displacement
    of the affine shear is the periodic repetition of the original's, hence G is unchanged.

    Parameters
    ----------
    p : Packing
        State at gamma = 0 (a sheared Lees–Edwards box does not tile by plain shifts).
    reps : int
        Copies per direction, >= 1.

    Returns
    -------
    Packing with fresh neighbor list; velocities zero; tangential history not copied (the
    tile of a frictionless FB state, or of one just after friction is switched on, xi_T = 0).
    """
    if not isinstance(reps, (int, np.integer)) or reps < 1:
        raise ValueError(f"reps must be an integer >= 1, got {reps!r}")
    if p.gamma != 0.0:
        raise ValueError(f"tile_packing needs gamma = 0 (got gamma = {p.gamma}); tile before "
                         "shearing")
    a, b = np.meshgrid(np.arange(reps), np.arange(reps), indexing="ij")
    shift = np.stack([a.ravel(), b.ravel()], axis=1) * p.L            # (reps^2, 2)
    q = np.repeat(p.q[None], reps * reps, axis=0).copy()
    q[:, :, :2] += shift[:, None, :]
    q = q.reshape(-1, 3)
    rep = lambda x: np.tile(x, reps * reps)  # noqa: E731
    n = q.shape[0]
    return Packing(q, np.zeros((n, 3)), rep(p.diam), rep(p.mass), rep(p.inertia),
                   float(reps * p.L), 0.0, Contacts(p.contacts.skin))


def timed(fn, *args, **kw):
    """(result, wall time [s]) of ``fn(*args, **kw)``.

    Parameters
    ----------
    fn : callable
        What to time.
    *args, **kw
        Its arguments.

    Returns
    -------
    result : object
    seconds : float
        Wall time [s].
    """
    t0 = time.perf_counter()
    out = fn(*args, **kw)
    return out, time.perf_counter() - t0




# --- shared helpers --------------------------------------------------------------------------------

def fb_packing(n: int, phi: float, seed: int, *, increment: float = 1e-2,
               tol_intermediate: float | None = 1e-10) -> Packing:
    """Frictionless Hertzian FB packing of :func:`thesis_repro.studies.ch3_spectra.prepare_packings` (cached).

    Parameters
    ----------
    n : int
        Number of grains N.
    phi : float
        Area fraction [dimensionless].
    seed : int
        Seed of the random start.
    increment : float
        Compression increment Delta phi [dimensionless] (Sec. 2.3).
    tol_intermediate : float or None
        F_Th of the intermediate relaxations [k_N d^{3/2} for Hertz, k_N d for Hooke]; None
        relaxes only at the target.

    Returns
    -------
    Packing
    """
    return prepare_packings(n, (phi,), (seed,), increment=increment,
                            tol_intermediate=tol_intermediate)[(seed, phi)]


def theory_G(p: Packing, model: ContactModel) -> float:
    """G = G_A + G_NA by the sparse direct solve on the rattler-free dof [G*] (Eq. 3.33).

    Parameters
    ----------
    p : Packing
        FB state.
    model : ContactModel
        Force law.

    Returns
    -------
    float
        G [G* = k_N d^{1/2}].
    """
    keep = find_rattlers(p, 2).dof_mask()
    if not model.frictional:
        keep = keep.copy()
        keep[2::3] = False
    return float(linear_response(p, model, keep=keep, eigen=False, thesis=False)["G_direct"])


def _best(x, err):
    err = np.asarray(err, float)
    k = int(np.nanargmin(err))
    return float(np.asarray(x)[k]), float(err[k])


# --- knob 1: time step ------------------------------------------------------------------------------

def knob_dt(p0: Packing, kt: float = 1.0, *, dts=(0.04, 0.02, 0.01, 0.005, 0.0025),
            t_final: float = 2.0, v_scale: float = 1e-2, seed: int = 0, ref_factor: int = 8):
    """Global error of q at fixed time T versus the Verlet time step dt (Eqs. 2.42-2.44) for a
    DEM packing with the Chapter 3 model (Hertz + tangential spring + contact dashpots).

    The FB packing (friction switched on) gets random velocities of size ``v_scale`` [d/t0]
    (seeded); it is integrated to ``t_final`` with each dt, and the reference is the same run
    with dt_min / ``ref_factor``.  The error is max_i,alpha |q(T; dt) - q_ref(T)| [d] (the
    reference's own error is ~ ref_factor^-p of the smallest dt's).  Cost = number of steps
    (one force evaluation each) and wall time [s].

    Parameters
    ----------
    p0 : Packing
        FB start state (from :func:`fb_packing` or :func:`harmonic_packing`).
    kt : float
        k_T / k_N [dimensionless] of the Chapter 3 model.
    dts : sequence of float
        Time steps [t0].
    t_final : float
        Integration time T [t0].
    v_scale : float
        Size of the random start velocities [d/t0].
    seed : int
        Seed of the velocities.
    ref_factor : int
        The reference runs with dt_min / ref_factor.

    Returns
    -------
    dict
        One array per column (one entry per point) and the scalars of the run:
        ``dt`` [t0], ``err_q`` [d], ``steps``, ``wall`` [s], ``order`` (fitted slope).
    """
    model = thesis_hertz(kt)
    base = with_friction(p0)
    rng = np.random.default_rng(seed)
    v0 = rng.normal(scale=v_scale, size=base.q.shape)
    v0[:, :2] -= v0[:, :2].mean(axis=0)

    def run(dt):
        p = base.copy()
        p.v[:] = v0
        nsteps = int(round(t_final / dt))
        t0 = time.perf_counter()
        velocity_verlet(p, model, dt, nsteps)
        return p.q.copy(), nsteps, time.perf_counter() - t0

    dts = np.asarray(sorted(dts, reverse=True), float)
    q_ref, n_ref, _ = run(dts.min() / ref_factor)
    err, steps, wall = [], [], []
    for dt in dts:
        q, ns, w = run(dt)
        err.append(np.abs(q - q_ref).max())
        steps.append(ns)
        wall.append(w)
    err = np.array(err)
    ok = err > 1e-14
    slope = float(np.polyfit(np.log(dts[ok]), np.log(err[ok]), 1)[0]) if ok.sum() >= 2 else math.nan
    return dict(dt=dts, err_q=err, steps=np.array(steps), wall=np.array(wall), order=slope,
                kt=kt, t_final=t_final, v_scale=v_scale, ref_steps=n_ref, N=p0.n)


# --- knob 2: force threshold ------------------------------------------------------------------------

def knob_fth(p0: Packing, kt: float = 1e-4, *, tols=(1e-6, 1e-8, 1e-10, 1e-12, 1e-14),
             dgamma: float = 1e-6):
    """Simulated G (step strain ``dgamma`` + FIRE to F_Th, Eq. 3.18) versus F_Th.

    Both the start state and the strained state are relaxed to the same F_Th (the start from
    the F_Th = 1e-14 snapshot, so looser thresholds return it unchanged).  Error against the
    F_Th = 1e-14 simulation and against theory (sparse solve); cost = FIRE iterations of the
    strained-state relaxation and wall time.

    Parameters
    ----------
    p0 : Packing
        FB start state (from :func:`fb_packing` or :func:`harmonic_packing`).
    kt : float
        k_T / k_N [dimensionless] of the Chapter 3 model.
    tols : sequence of float
        F_Th values [k_N d^{3/2}].
    dgamma : float
        Step strain [dimensionless].

    Returns
    -------
    dict
        One array per column (one entry per point) and the scalars of the run:
        ``F_th`` [k_N d^{3/2}], ``G`` [G*], ``err_ref``, ``err_theory`` [dimensionless],
        ``iterations``, ``wall`` [s].
    """
    model = thesis_hertz(kt)
    p = with_friction(p0)
    G_th = theory_G(p, model)
    G, it, wall = [], [], []
    for tol in tols:
        t0 = time.perf_counter()
        sim = simulated_rigidity(p, model, dgamma, tol=tol)
        wall.append(time.perf_counter() - t0)
        G.append(sim.G)
        it.append(sim.iterations)
    G = np.array(G)
    tols = np.asarray(tols, float)
    G_ref = G[np.argmin(tols)]
    return dict(F_th=tols, G=G, err_ref=np.abs(G - G_ref) / abs(G_ref),
                err_theory=np.abs(G - G_th) / abs(G_th), iterations=np.array(it),
                wall=np.array(wall), G_theory=G_th, dgamma=dgamma, kt=kt, N=p0.n)


# --- knob 3: strain step -----------------------------------------------------------------------------

def knob_dgamma(p0: Packing, kt: float = 1e-4, *,
                dgammas=(1e-10, 1e-9, 1e-8, 1e-7, 1e-6, 1e-5, 1e-4, 1e-3), tol: float = F_TH):
    """|G_sim(Delta gamma) - G_theory| / G_theory: round-off (F_Th floor ~ F_Th / Delta gamma) at
    small steps, truncation (non-linearity, contact changes) at large ones; optimum marked.

    Parameters
    ----------
    p0 : Packing
        FB start state (from :func:`fb_packing` or :func:`harmonic_packing`).
    kt : float
        k_T / k_N [dimensionless] of the Chapter 3 model.
    dgammas : sequence of float
        Step strains [dimensionless].
    tol : float
        F_Th of the relaxations [k_N d^{3/2}].

    Returns
    -------
    dict
        One array per column (one entry per point) and the scalars of the run:
        ``dgamma``, ``G`` [G*], ``err`` [dimensionless], ``iterations``, ``wall`` [s],
        ``contacts_changed``, ``dgamma_opt``, ``err_opt``.
    """
    model = thesis_hertz(kt)
    p = with_friction(p0)
    G_th = theory_G(p, model)
    G, it, wall, changed = [], [], [], []
    for dg in dgammas:
        t0 = time.perf_counter()
        sim = simulated_rigidity(p, model, dg, tol=tol)
        wall.append(time.perf_counter() - t0)
        G.append(sim.G)
        it.append(sim.iterations)
        changed.append(sim.contacts_changed)
    G = np.array(G)
    err = np.abs(G - G_th) / abs(G_th)
    dg_opt, err_opt = _best(dgammas, err)
    return dict(dgamma=np.asarray(dgammas, float), G=G, err=err, iterations=np.array(it),
                wall=np.array(wall), contacts_changed=np.array(changed), G_theory=G_th,
                dgamma_opt=dg_opt, err_opt=err_opt, kt=kt, N=p0.n)


# --- knob 4: compression increment --------------------------------------------------------------------

def low_frequency_stats(p: Packing, model: ContactModel, omega_low: float = 0.1) -> dict:
    """Contact number, lowest non-zero frequency and fraction of modes below ``omega_low``
    [1/t0] of M^{-1}J of the backbone (dense eigen-decomposition).

    The backbone is the packing without its rattlers and their contacts
    (:func:`thesis_repro.analysis.matrices.backbone_jacobian`, App. D.1): deleting only the
    rattlers' rows and columns would leave the stiffness of their contacts on the backbone's
    diagonal, as if the rattlers were pinned, and lift the backbone's translational zero modes.

    Parameters
    ----------
    p : Packing
        FB state.
    model : ContactModel
        Force law.
    omega_low : float
        Frequency bound [1/t0].

    Returns
    -------
    dict
        ``Z`` (contacts between backbone grains per backbone grain), ``omega_min`` [1/t0],
        ``frac_low`` [dimensionless], ``n_rattlers``.
    """
    rat = find_rattlers(p, 2)
    keep = rat.dof_mask()
    cg = mx.contact_geometry(p, model)
    J = mx.backbone_jacobian(p, model, rat.rattler, geometry=cg).toarray()[np.ix_(keep, keep)]
    md = eigenmodes(J, p.gmass.ravel()[keep], vectors=False, check=False)
    lam = np.real(md.lam)
    om = np.sqrt(lam[lam > 1e-12])
    nb = int((~rat.rattler).sum())
    n_bb = int(np.sum(~rat.rattler[cg.i] & ~rat.rattler[cg.j]))
    z = 2.0 * n_bb / max(nb, 1)
    return dict(Z=z, omega_min=float(om.min()) if om.size else math.nan,
                frac_low=float(np.mean(om < omega_low)) if om.size else math.nan,
                n_rattlers=int(rat.rattler.sum()))


def knob_compression(n: int, seeds, *, increments=(1e-2, 3e-3, 1e-3), phi: float = 0.90,
                     kt: float = 1e-4, tol_intermediate: float | None = 1e-10):
    """Compression increment Phi (Sec. 2.3): G (theory), contact number Z, low-frequency DOS
    statistics versus the wall time of the preparation (random start at 0.6 included).

    Parameters
    ----------
    n : int
        Number of grains N.
    seeds : sequence of int
        Seeds of the random starts.
    increments : sequence of float
        Compression increments Delta phi [dimensionless].
    phi : float
        Target area fraction [dimensionless].
    kt : float
        k_T / k_N [dimensionless] of the Chapter 3 model.
    tol_intermediate : float or None
        F_Th of the intermediate relaxations [k_N d^{3/2}].

    Returns
    -------
    dict
        One array per column (one entry per point) and the scalars of the run:
        ``increment``, ``seed``, ``wall`` [s], ``G`` [G*], ``Z``, ``omega_min`` [1/t0],
        ``frac_low``, ``n_rattlers``.
    """
    model = thesis_hertz(kt)
    rows = []
    random_start(n, FREE, seed=seeds[0])          # warm-up: numba compilation is not a cost
    for inc in increments:
        for seed in seeds:
            t0 = time.perf_counter()
            p = random_start(n, FREE, seed=seed)
            p = compress(p, FREE, [phi], increment=inc, tol_intermediate=tol_intermediate)[phi][0]
            wall = time.perf_counter() - t0
            q = with_friction(p)
            st = low_frequency_stats(q, model)
            rows.append(dict(increment=inc, seed=seed, wall=wall, G=theory_G(q, model), **st))
    return {k: np.array([r[k] for r in rows]) for k in rows[0]} | dict(N=n, phi=phi, kt=kt)


# --- knob 6: system size ------------------------------------------------------------------------------

def knob_size(ns, seeds, *, phi: float = 0.90, kt: float = 1e-4, increment: float = 1e-2,
              tol_intermediate: float | None = 1e-10, dense_max: int = 1024):
    """System size N: G, G_NA, the DOS peak (omega of the largest D on the thesis's bins) and
    costs (preparation wall time without cache, analysis wall time).

    Parameters
    ----------
    ns : sequence of int
        System sizes N.
    seeds : sequence of int
        Seeds per size.
    phi : float
        Area fraction [dimensionless].
    kt : float
        k_T / k_N [dimensionless] of the Chapter 3 model.
    increment : float
        Compression increment Delta phi [dimensionless].
    tol_intermediate : float or None
        F_Th of the intermediate relaxations [k_N d^{3/2}].
    dense_max : int
        Largest N whose DOS peak is computed (dense eigen-decomposition).

    Returns
    -------
    dict
        One array per column (one entry per point) and the scalars of the run:
        ``N``, ``seed``, ``G``, ``GA``, ``GNA`` [G*], ``omega_peak`` [1/t0], ``t_prep``,
        ``t_solve``, ``t_eig`` [s].
    """
    from thesis_repro.analysis.modes import bin_centers, density_of_states, log_bin_edges
    model = thesis_hertz(kt)
    rows = []
    for n in ns:
        for seed in seeds:
            t0 = time.perf_counter()
            # the compression path itself, not its store record: its cost is what is measured
            p0 = prepare(n, (phi,), ContactModel(normal="hertz"), seed=seed, increment=increment,
                         tol=F_TH, tol_intermediate=tol_intermediate,
                         relaxer=prep_relaxer(tol_intermediate))[phi]
            t_prep = time.perf_counter() - t0
            p = with_friction(p0)
            t0 = time.perf_counter()
            keep = find_rattlers(p, 2).dof_mask()
            lr = linear_response(p, model, keep=keep, eigen=False, thesis=False)
            t_solve = time.perf_counter() - t0
            peak, t_eig = math.nan, math.nan
            if n <= dense_max:
                t0 = time.perf_counter()
                md = eigenmodes(mx.jacobian(p, model).toarray(), p.gmass.ravel(),
                                vectors=False, check=False)
                t_eig = time.perf_counter() - t0
                lam = np.real(md.lam)
                om = np.sqrt(lam[lam > 1e-12])
                edges = log_bin_edges()
                D = density_of_states([om], 3 * n, edges)
                peak = float(bin_centers(edges)[int(np.argmax(D))])
            rows.append(dict(N=n, seed=seed, G=lr["G_direct"], GA=lr["GA"], GNA=lr["GNA_direct"],
                             omega_peak=peak, t_prep=t_prep, t_solve=t_solve, t_eig=t_eig))
    return {k: np.array([r[k] for r in rows]) for k in rows[0]} | dict(phi=phi, kt=kt)


# --- knob 7: solvers ----------------------------------------------------------------------------------

def knob_solver(packings, kt: float = 1e-4, *, repeat: int = 1):
    """eig (left + right) vs eigh vs sparse direct solve vs shift-invert, per packing.

    G_NA from the eig and eigh expansions is compared with the direct solve (relative
    difference); the lowest non-zero eigenvalue of M^{-1}J from shift-invert ARPACK
    (sigma = 0 on the rattler-free, translation-pinned block) with that of the dense eigh.
    Times are the best of ``repeat`` [s], dense LAPACK on one BLAS thread.

    Parameters
    ----------
    packings : sequence of Packing
        FB states.
    kt : float
        k_T / k_N [dimensionless] of the Chapter 3 model.
    repeat : int
        Timings per solver (the best is kept).

    Returns
    -------
    dict
        One array per column (one entry per point) and the scalars of the run:
        ``N``, ``t_solve``, ``t_eig``, ``t_eigh``, ``t_shift`` [s], ``err_eig``, ``err_eigh``,
        ``err_shift`` [dimensionless], ``symmetric``.
    """
    from thesis_repro.analysis._threads import blas_threads
    with blas_threads(1):
        return _knob_solver(packings, kt, repeat)


def _knob_solver(packings, kt, repeat):
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla
    model = thesis_hertz(kt)
    rows = []
    for p0 in packings:
        p = with_friction(p0)
        d = derivatives(p, model, normal_part=False)
        mass = p.gmass.ravel()
        keep = find_rattlers(p, 2).dof_mask()
        Jd = d["J"].toarray()

        def best(fn):
            t = math.inf
            for _ in range(repeat):
                out, w = timed(fn)
                t = min(t, w)
            return out, t

        dr, t_solve = best(lambda: nonaffine_direct(d["J"], d["b"], d["s"], keep=keep,
                                                    mass=mass))
        me, t_eig = best(lambda: eigenmodes(Jd, mass, symmetric=False))
        mh, t_eigh = best(lambda: eigenmodes(Jd, mass, symmetric=True))
        ge = nonaffine_eigen(d["J"], d["b"], d["s"], mass=mass, modes=me).G_NA
        gh = nonaffine_eigen(d["J"], d["b"], d["s"], mass=mass, modes=mh).G_NA
        lam_h = np.real(mh.lam)
        lam_min_dense = float(lam_h[lam_h > 1e-12].min())
        # shift-invert on the symmetric M^{-1/2} J M^{-1/2}, rattlers removed, one grain pinned
        idx = np.flatnonzero(keep)
        idx = idx[2:] if idx.size > 2 else idx
        w = 1.0 / np.sqrt(mass[idx])
        A = sp.diags(w) @ d["J"][idx][:, idx] @ sp.diags(w)
        A = (0.5 * (A + A.T)).tocsc()

        def si():
            return spla.eigsh(A, k=1, sigma=0.0, which="LM", return_eigenvectors=False)
        lam_si, t_si = best(si)
        rows.append(dict(N=p.n, t_solve=t_solve, t_eig=t_eig, t_eigh=t_eigh, t_shift=t_si,
                         err_eig=abs(ge - dr.G_NA) / abs(dr.G_NA),
                         err_eigh=abs(gh - dr.G_NA) / abs(dr.G_NA),
                         err_shift=abs(float(lam_si[0]) - lam_min_dense) / lam_min_dense,
                         symmetric=bool(mx.is_symmetric(d["J"]))))
    return {k: np.array([r[k] for r in rows]) for k in rows[0]} | dict(kt=kt)


# --- Chapter 4 (harmonic) packings ---------------------------------------------------------------

def harmonic_packing(n: int, phi: float, seed: int, *, increment: float = 1e-2,
                     tol_intermediate: float | None = 1e-10) -> Packing:
    """Frictionless Hooke FB packing, friction switched on (Chapter 4 start state, xi_T = 0).

    Parameters
    ----------
    n : int
        Number of grains N.
    phi : float
        Area fraction [dimensionless].
    seed : int
        Seed of the random start.
    increment : float
        Compression increment Delta phi [dimensionless] (Sec. 2.3).
    tol_intermediate : float or None
        F_Th of the intermediate relaxations [k_N d^{3/2} for Hertz, k_N d for Hooke]; None
        relaxes only at the target.

    Returns
    -------
    Packing
    """
    free = ContactModel(normal="hooke")
    p = random_start(n, free, seed=seed)
    p = compress(p, free, [phi], increment=increment, tol_intermediate=tol_intermediate)[phi][0]
    return with_friction(p)


# --- knob 8: relaxer ------------------------------------------------------------------------------------

def knob_relaxer(p0: Packing, *, tols=(1e-8, 1e-11, 1e-14), dgamma: float = 1e-4,
                 methods=("damped", "fire", "newton", "fire+newton"),
                 damped_max_steps: int = 200_000):
    """Relaxers of :mod:`thesis_repro.protocols.relax` after one AQS step (harmonic model,
    ``thesis_harmonic(1)``): cost (wall time, iterations) to reach each F_Th and the error of
    the step's g_sim = Delta sigma / Delta gamma against FIRE+Newton at 1e-14.  Damped dynamics
    is capped at ``damped_max_steps`` (unconverged points are flagged).

    Parameters
    ----------
    p0 : Packing
        FB start state (from :func:`fb_packing` or :func:`harmonic_packing`).
    tols : sequence of float
        F_Th values [k_N d].
    dgamma : float
        The AQS step [dimensionless].
    methods : sequence of str
        Relaxers (:data:`thesis_repro.protocols.relax.METHODS`).
    damped_max_steps : int
        Step cap of damped dynamics.

    Returns
    -------
    dict
        One array per column (one entry per point) and the scalars of the run:
        ``method``, ``tol`` [k_N d], ``wall`` [s], ``iterations``, ``converged``,
        ``residual`` [k_N d], ``g`` [k_N], ``err`` [dimensionless], ``g_ref`` [k_N].
    """
    from thesis_repro.kernel.model import thesis_harmonic
    from thesis_repro.protocols.relax import relax_to_fb
    model = thesis_harmonic(1.0)
    s0 = shear_stress(p0, model, symmetrized=True)
    rows = []
    for meth in methods:                          # warm-up: numba compilation is not a cost
        p = p0.copy()
        step_strain(p, dgamma)
        relax_to_fb(p, model, max(tols), method=meth, damped_max_steps=damped_max_steps)
    for meth in methods:
        for tol in tols:
            p = p0.copy()
            step_strain(p, dgamma)
            t0 = time.perf_counter()
            st = relax_to_fb(p, model, tol, method=meth, damped_max_steps=damped_max_steps)
            wall = time.perf_counter() - t0
            rows.append(dict(method=meth, tol=tol, wall=wall, iterations=st.iterations,
                             converged=st.converged, residual=st.residual,
                             g=(shear_stress(p, model, symmetrized=True) - s0) / dgamma))
    out = {k: np.array([r[k] for r in rows]) for k in rows[0]}
    ref = (out["method"] == "fire+newton") & (out["tol"] == min(tols))
    g_ref = float(out["g"][ref][0])
    out["err"] = np.abs(out["g"] - g_ref) / abs(g_ref)
    return out | dict(g_ref=g_ref, dgamma=dgamma, N=p0.n)


# --- knob 5: backtracking floor --------------------------------------------------------------------------

def knob_backtracking(p0: Packing, *, dgamma_in: float = 1e-3,
                      floors=(1e-3, 1e-4, 1e-5, 1e-6, 1e-7), gamma_max: float = 0.05):
    """Backtracking floor Delta gamma_Th (App. G): strain gamma_c of the first plastic event
    versus the floor, and the cost (trial steps, wall time) of the AQS run to that event.
    The error is |gamma_c(floor) - gamma_c(smallest floor)|.

    Parameters
    ----------
    p0 : Packing
        FB start state (from :func:`fb_packing` or :func:`harmonic_packing`).
    dgamma_in : float
        Initial strain step Delta gamma_in [dimensionless].
    floors : sequence of float
        Backtracking floors Delta gamma_Th [dimensionless].
    gamma_max : float
        Largest strain of the run [dimensionless].

    Returns
    -------
    dict
        One array per column (one entry per point) and the scalars of the run:
        ``floor``, ``gamma_c``, ``err`` [dimensionless], ``trials``, ``wall`` [s],
        ``n_events``.
    """
    from thesis_repro.protocols.aqs import AQSConfig, run_aqs
    from thesis_repro.kernel.model import thesis_harmonic
    model = thesis_harmonic(1.0)
    rows = []
    for fl in floors:
        cfg = AQSConfig(dgamma_in=dgamma_in, dgamma_th=fl, gamma_max=gamma_max,
                        jacobian_g=False)
        t0 = time.perf_counter()
        res = run_aqs(p0, model, cfg)
        wall = time.perf_counter() - t0
        gc = Event.of(res.events[0]).gamma_minus if res.events and "scalars" in res.events[0] \
            else math.nan
        if res.events and "scalars" not in res.events[0]:
            gc = float(res.events[0].get("gamma_minus", math.nan))
        rows.append(dict(floor=fl, gamma_c=gc, trials=res.trials, wall=wall,
                         n_events=len(res.events)))
    out = {k: np.array([r[k] for r in rows]) for k in rows[0]}
    out["err"] = np.abs(out["gamma_c"] - out["gamma_c"][np.argmin(out["floor"])])
    return out | dict(dgamma_in=dgamma_in, N=p0.n)


# ---------------------------------------------------------------------------------------------
# The appendix's knobs per scale (chapters/appX_speed_accuracy.py)

def appx_params(scale: str) -> dict:
    """Settings of every knob scanned by Appendix X at ``scale`` ('quick' or 'paper'):
    packing (n, phi, seed(s), k_T/k_N), time steps dts [t0], force thresholds tols [k_N d],
    strain steps dgammas, compression increments, backtracking floors, sizes, solver sizes and
    relaxer thresholds.

    Parameters
    ----------
    scale : {"quick", "paper"}
        Scale of the run.

    Returns
    -------
    dict
        The settings above, by knob name.
    """
    if scale == "quick":
        return dict(n=32, phi=0.90, seed=1, seeds=(1, 2), kt=1e-4,
                    dts=(0.04, 0.02, 0.01, 0.005, 0.0025),
                    tols=(1e-6, 1e-8, 1e-10, 1e-12, 1e-14),
                    dgammas=(1e-10, 1e-9, 1e-8, 1e-7, 1e-6, 1e-5, 1e-4, 1e-3),
                    increments=(1e-2, 3e-3, 1e-3), floors=(1e-3, 1e-4, 1e-5, 1e-6),
                    sizes=(16, 32, 64, 128), solver_sizes=(32, 64, 128),
                    relax_tols=(1e-8, 1e-11, 1e-14))
    if scale == "paper":
        return dict(n=128, phi=0.90, seed=1, seeds=(1, 2, 3, 4, 5), kt=1e-4,
                    dts=(0.04, 0.02, 0.01, 0.005, 0.0025, 0.00125),
                    tols=(1e-6, 1e-7, 1e-8, 1e-9, 1e-10, 1e-11, 1e-12, 1e-13, 1e-14),
                    dgammas=tuple(10.0 ** k for k in range(-10, -2)) + (3e-3,),
                    increments=(1e-2, 1e-3, 1e-4), floors=(1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8),
                    sizes=(64, 128, 256, 512, 1024, 2048, 4096),
                    solver_sizes=(64, 128, 256, 512, 1024), relax_tols=(1e-8, 1e-10, 1e-12, 1e-14))
    raise ValueError(f"scale must be 'quick' or 'paper', got {scale!r}")


#: (thesis setting, quick-scale setting) per knob of Appendix X
APPX_MARK = dict(dt=(0.01, 0.01), fth=(1e-14, 1e-14), dgamma=(1e-6, 1e-6), inc=(1e-4, 1e-2),
                 floor=(1e-10, 1e-4), N=(1024, 128))


def measured(name: str, scale: str, P: dict, fn, *args, version: int | None = None, **kw):
    """An atlas measurement as one record of the result store (``appX_<name>``): computed once
    (with its wall times), loaded by later runs and by `thesis-repro figures`.  Its inputs all
    follow from the scale's parameters ``P`` (:func:`appx_params`), which are the record's key.

    Parameters
    ----------
    name : str
        Measurement name; the record's unit is ``appX_<name>``.
    scale : {"quick", "paper"}
        Scale of the run (part of the key).
    P : dict
        The scale's settings (:func:`appx_params`; part of the key).
    fn : callable
        The measurement, ``fn(*args, **kw)``.
    *args, **kw
        Its arguments; ``kw`` is part of the key.
    version : int, optional
        The measurement's reading, part of the key when set: raised when what ``fn`` computes
        changes, so that records of the old reading are not reused.

    Returns
    -------
    object
        What ``fn`` returned (decoded from the record when it was stored).
    """
    from thesis_repro.store.cached import cached
    key = {"scale": scale, "P": P, "kw": kw}
    if version is not None:
        key["version"] = int(version)
    return cached(f"appX_{name}", key, fn, *args, **kw)
