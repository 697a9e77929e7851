"""Sample pipeline of Chapter 3: packings, spectra and linear-response rigidity (plain arrays).

Packings are built once per (seed, phi) on one frictionless compression path
(:func:`thesis_repro.protocols.prepare.prepare` with the frictionless Hertz model), stored as records
``ch3_packing`` (one per seed x phi) of the result store :class:`thesis_repro.store.records.Store`
(default root ``THESIS_REPRO_RESULTS`` or ``./results``), and reused for every k_T/k_N: friction is switched on from the same frictionless FB state
(theta_i = 0, xi_T = 0, Sec. 2.3.2), which with xi_T = 0 is already force balanced, so no
relaxation is needed (checked: the residual is the frictionless one, < F_Th).

:func:`analyse` returns, for one packing and one k_T/k_N, the spectrum of M^{-1}J (omega, psi^T,
psi^R, p_n; with and without rattlers), optionally the effective-Hessian spectra (App. E) and the
rigidities (G_A; G_NA direct / eigen-expansion / thesis formula; simulated G).  Results of
:func:`analyse` are stored per (N, phi, k_T, seed, options) as one record ``ch3_sample``.

Both kinds of records are computed by :func:`thesis_repro.store.sweep.run_sweep`: serially in the
calling process by default, on a local process pool or a Dask cluster with ``workers`` > 1 or
``scheduler`` (:func:`thesis_repro.store.settings.workers` / ``scheduler`` when not given, i.e.
``thesis-repro --workers N`` / ``--scheduler``).  The records are written by the calling
process, so workers need no access to the store, and they are the same bit for bit whichever
executor computed them (tests/test_ch3_parallel.py).
"""
from __future__ import annotations

import numpy as np

from thesis_repro.kernel.model import ContactModel, thesis_hertz
from thesis_repro.kernel.packing import Packing, packing_arrays, packing_from_arrays
from thesis_repro.studies import scales as _scales
from thesis_repro.protocols.prepare import F_TH, prepare, residual, switch_on_friction
from thesis_repro.store.records import Store, UnitResult, unit_key
from thesis_repro.store.sweep import executor_args, run_sweep

#: bump when the content of cached analyses changes
SCHEMA = 4
#: schema of the records without spectra: schema 4 changed only the backbone (``nr_``)
#: spectrum (rattlers removed with their contacts), so records of G alone keep schema 3
SCHEMA_NO_SPECTRA = 3
#: the Chapter 3 grids of :mod:`thesis_repro.studies.scales` (the one table of both scales)
QUICK = _scales.ch3_grid("quick")
PAPER = _scales.ch3_grid("paper")


def parameters(scale: str, which: str = "main") -> dict:
    """Chapter-3 grid ``which`` at ``scale`` (:data:`thesis_repro.studies.scales.CH3`).

    'main' — quick: N = 128, 3 samples, Phi = 1e-2; paper: the thesis's N = 1024, 10 samples,
    Phi = 1e-4 (Figs 3.3-3.8, 3.11-3.13, D.1, D.2).  'small' — paper: N = 128, 5 samples
    (Figs 3.2, 3.9, 3.10); quick: the quick main grid.

    Parameters
    ----------
    scale : str
        ``"quick"`` or ``"paper"``.
    which : str
        ``"main"`` or ``"small"``.

    Returns
    -------
    dict
        Keys ``n, phis, kts, seeds, increment, tol_intermediate, dgamma``.
    """
    return _scales.ch3_grid(scale, which)


def _store(store) -> Store:
    return store if store is not None else Store()


# --- packings -------------------------------------------------------------------------------------

#: store unit of one frictionless FB packing (one sample x one phi of a compression path)
PACKING_UNIT = "ch3_packing"


#: Relaxer of the thesis's path (F_Th after every increment, ``tol_intermediate=None``, the
#: paper scale): "fire+newton" (relaxers.relax_frictionless: harmonic FIRE below jamming, FIRE
#: with the stiffness-scaled time step and Newton above), ~1.5 CPU-min per N = 1024 path
#: against > 37 CPU-min for the thesis's FIRE; its ensemble is compared with FIRE's on ten
#: seeds in docs/relaxer-speed.md.  Set this to "fire" for the thesis's FIRE on that path
#: (its records have their own store keys).  Paths with a looser intermediate tolerance
#: (quick scale) always use "fire".
PREP_RELAXER_THESIS_PATH = "fire+newton"


def prep_relaxer(tol_intermediate) -> str:
    """Relaxer of the compression increments (protocols.compress ``relaxer``) for a path.

    Parameters
    ----------
    tol_intermediate : float or None
        Force tolerance of the intermediate increments [k_N d^{3/2}]; None: every increment to
        F_Th (the thesis's path, :data:`PREP_RELAXER_THESIS_PATH`).

    Returns
    -------
    str
        The relaxer's name.
    """
    return PREP_RELAXER_THESIS_PATH if tol_intermediate is None else "fire"


def packing_params(n, phis, seed, increment, tol_intermediate, phi) -> dict:
    """Store parameters of the packing of ``seed`` at ``phi`` on the compression path ``phis``.

    A relaxer other than the thesis's FIRE is part of the key (``relaxer``); FIRE packings keep
    the key they had before the option existed, so no record is reused across relaxers.

    Parameters
    ----------
    n : int
        Number of grains.
    phis : sequence of float
        Area fractions of the compression path [dimensionless].
    seed : int
        Seed of the initial configuration.
    increment : float
        Compression increment Phi of the area fraction [dimensionless].
    tol_intermediate : float or None
        Force tolerance of the intermediate increments [k_N d^{3/2}] (None: F_Th).
    phi : float
        Area fraction of the packing [dimensionless].

    Returns
    -------
    dict
        The record's parameters.
    """
    d = dict(n=int(n), path_phis=sorted(float(p) for p in phis), seed=int(seed),
             increment=float(increment),
             tol_intermediate=None if tol_intermediate is None else float(tol_intermediate),
             tol=F_TH, phi=float(phi), model="hertz_frictionless", protocol="prepare")
    if prep_relaxer(tol_intermediate) != "fire":
        d["relaxer"] = prep_relaxer(tol_intermediate)
    return d


def _fb_status(p: Packing) -> dict:
    """Status of a packing record: its residual max |F~| against F_Th (Eq. 2.37)."""
    res = residual(p, ContactModel(normal="hertz"))
    return dict(converged=bool(res < F_TH), residual=float(res), tol=F_TH)


def packing_path_unit(points: list) -> list:
    """Batched sweep unit: the compression path of one seed, the packings at the points' phi.

    The path runs through every phi of ``path_phis`` (the packings at later phi depend on the
    earlier ones) and the packings asked for are returned.

    Parameters
    ----------
    points : list of dict
        :func:`packing_params` of one seed and one path (``path_phis``).

    Returns
    -------
    list of UnitResult
        One :class:`~thesis_repro.store.records.UnitResult` per point (arrays
        :func:`thesis_repro.kernel.packing.packing_arrays`, status :func:`_fb_status`).
    """
    p0 = points[0]
    snaps = prepare(p0["n"], tuple(p0["path_phis"]), ContactModel(normal="hertz"),
                    seed=p0["seed"], increment=p0["increment"], tol=F_TH,
                    tol_intermediate=p0["tol_intermediate"],
                    relaxer=prep_relaxer(p0["tol_intermediate"]))
    return [UnitResult(packing_arrays(snaps[pt["phi"]]), status=_fb_status(snaps[pt["phi"]]))
            for pt in points]


def _check_force_balanced(snaps, n, seed):
    """RuntimeError if a packing of ``snaps`` ({phi: Packing}) is not at F_Th."""
    free = ContactModel(normal="hertz")
    for phi, p in snaps.items():
        res = residual(p, free)
        if not res < F_TH:
            raise RuntimeError(f"packing N={n} seed={seed} phi={phi} is not force balanced: "
                               f"residual {res:.3e} >= F_Th {F_TH:.1e}")


def prepare_packings(n: int, phis, seeds, *, increment: float = 1e-2,
                     tol_intermediate: float | None = 1e-10, store=None,
                     workers: int | None = None, scheduler: str | None = None,
                     progress: bool = False) -> dict:
    """Frictionless Hertzian FB packings (Sec. 2.3, SPEC §2).

    One compression path per seed through all ``phis`` (increment Phi, intermediate increments
    relaxed to ``tol_intermediate``, snapshots to F_Th).  Every (seed, phi) is one record
    ``ch3_packing`` of ``store`` (default :class:`~thesis_repro.store.records.Store`), with its
    residual as status; the missing ones are computed by :func:`packing_path_unit`, one path
    per seed, on the executor of ``workers`` / ``scheduler`` (module docstring).  The packings
    returned are the stored ones.

    Parameters
    ----------
    n : int
        Number of grains.
    phis : sequence of float
        Area fractions of the snapshots [dimensionless].
    seeds : iterable of int
        Seeds of the initial configurations.
    increment : float
        Compression increment Phi of the area fraction [dimensionless].
    tol_intermediate : float or None
        Force tolerance of the intermediate increments [k_N d^{3/2}] (None: F_Th).
    store : Store, optional
        The result store (default :class:`~thesis_repro.store.records.Store`).
    workers : int, optional
        Number of worker processes (default :func:`thesis_repro.store.settings.workers`).
    scheduler : str, optional
        Dask scheduler address (default :func:`thesis_repro.store.settings.scheduler`).
    progress : bool
        Show a progress bar.

    Returns
    -------
    dict
        ``{(seed, phi): Packing}``.

    Raises
    ------
    NotComputedError
        If a record is missing and the store may not compute (``THESIS_REPRO_NO_COMPUTE``).
    RuntimeError
        If a packing is not force balanced (residual >= F_Th) or a path failed.
    """
    phis = tuple(sorted(float(p) for p in phis))
    seeds = list(seeds)
    points = [packing_params(n, phis, seed, increment, tol_intermediate, phi)
              for seed in seeds for phi in phis]
    res = run_sweep(packing_path_unit, points, name=PACKING_UNIT, store=_store(store),
                    **executor_args(workers, scheduler), progress=bool(progress),
                    desc=f"ch3 packings N={n}", batch=lambda p: p["seed"],
                    label=lambda p: f"{PACKING_UNIT} N={n} seed={p['seed']} phi={p['phi']} "
                                    f"(increment {increment:g})").raise_on_failure()
    out = {(pt["seed"], pt["phi"]): packing_from_arrays(rec.arrays)
           for pt, rec in zip(points, res.records)}
    for seed in seeds:
        _check_force_balanced({phi: out[(seed, phi)] for phi in phis}, n, seed)
    return out


def with_friction(p: Packing) -> Packing:
    """Copy of a frictionless FB packing with friction switched on (theta = 0, xi_T = 0).

    Parameters
    ----------
    p : Packing
        A frictionless FB packing (not modified).

    Returns
    -------
    Packing
        The copy with friction switched on (Sec. 2.3.2).
    """
    q = p.copy()
    switch_on_friction(q)
    return q


# --- analysis of one sample -------------------------------------------------------------------------

def _spectrum_arrays(J, mass, prefix, keep=None, participation=True):
    """The spectrum of M^{-1} J as record arrays under ``prefix``; ``participation=False``
    leaves out psi_t, psi_r and p (the effective Hessian's spectra: Fig. 3.8 draws only D_H)."""
    from thesis_repro.analysis.modes import spectrum
    sp_, _ = spectrum(J, mass, keep=keep)
    out = {f"{prefix}omega": sp_.omega, f"{prefix}lam": sp_.lam,
           f"{prefix}included": sp_.included}
    if participation:
        out.update({f"{prefix}psi_t": sp_.psi_t, f"{prefix}psi_r": sp_.psi_r,
                    f"{prefix}p": sp_.p})
    out.update({f"{prefix}residual": np.float64(sp_.residual),
                f"{prefix}asymmetry": np.float64(sp_.asymmetry),
                f"{prefix}nmodes": np.int64(J.shape[0] if keep is None else int(np.sum(keep)))})
    return out


def analyse(p0: Packing, kt: float, *, spectra: bool = True, rigidity: bool = True,
            simulate: bool = False, hessian: bool = False, dgamma: float = 1e-6,
            z_th: int = 2, expansions: bool = True, fields: bool = True) -> dict:
    """Everything Chapter 3 measures on one packing at one k_T/k_N (plain arrays / floats).

    Parameters
    ----------
    p0 : Packing
        Frictionless FB packing (friction is switched on here).
    kt : float
        k_T/k_N >= 0 [dimensionless] (k_T = 0: the frictionless Hessian, 2N translational dof
        only).
    spectra : bool
        Spectrum of M^{-1} J: ``omega, lam, included, psi_t, psi_r, p`` (all 3N modes), the same
        for the backbone, the rattler grains removed with their contacts (prefix ``nr_``,
        :func:`thesis_repro.analysis.matrices.backbone_jacobian`), rattler mask ``rattler``.
    rigidity : bool
        ``GA, GNA_direct, GNA_eigen, GNA_I, GNA_II, GA_thesis, GNA_thesis_339, GNA_thesis_C`` and
        ``u_direct`` (see :func:`thesis_repro.analysis.rigidity.linear_response`), and
        ``jammed``; a packing that is not jammed
        (:func:`thesis_repro.analysis.rigidity.unjammed_message`) gets ``jammed = False`` and
        ``unjammed_reason`` instead of the rigidities, one whose pinned solve fails
        ``rigidity_error``.
    simulate : bool
        ``G_sim`` (step strain dgamma, FIRE to F_Th), ``u_sim``, ``sim_iterations``; with
        ``rigidity``, not for a packing found unjammed (its step strain meets no restoring
        force, and G_sim would be the relaxation's noise).
    hessian : bool
        Spectra of the effective Hessian of App. E in both readings (prefix ``hc_`` contact
        stiffnesses, ``hl_`` literal constants): ``omega, lam, included`` (no participation).
    dgamma : float
        Strain of the simulated step strain (Eq. 3.18) [dimensionless].
    z_th : int
        Contact number below which a grain is a rattler (Z_Th, App. D).
    expansions : bool
        With ``rigidity``: also the eigen-expansion and the thesis's formula (dense eigen
        decompositions); False gives only G_A and the sparse direct solve.
    fields : bool
        Keep the per-grain fields (``positions``, ``diam``, ``L``, ``u_direct``, ``u_sim``,
        ``u_aff``); False keeps only the scalars, spectra and the rattler mask (records of
        ~1 kB at N = 1024 instead of ~60 kB, for grids that need G only).

    Returns
    -------
    dict
        The arrays asked for, plus ``kt``, ``phi``, ``N``, ``rattler``, ``positions`` [d],
        ``diam`` [d] and ``L`` [d]; rigidities in [G*], omega in [1/t0].

    Raises
    ------
    ValueError
        If ``kt`` is negative or not finite.
    """
    from thesis_repro.analysis import matrices as mx
    from thesis_repro.analysis.rattlers import find_rattlers
    from thesis_repro.analysis.rigidity import linear_response
    from thesis_repro.protocols.shear import simulated_rigidity
    kt = float(kt)
    if not (np.isfinite(kt) and kt >= 0):
        raise ValueError(f"kt must be finite and >= 0, got {kt}")
    out = {"kt": np.float64(kt), "phi": np.float64(p0.phi), "N": np.int64(p0.n)}
    if kt == 0.0:
        model = ContactModel(normal="hertz")
        p = p0.copy()
    else:
        model = thesis_hertz(kt)
        p = with_friction(p0)
    rat = find_rattlers(p, z_th)
    out["rattler"] = rat.rattler
    mass = p.gmass.ravel()
    cg = mx.contact_geometry(p, model)
    J = mx.jacobian(p, model, geometry=cg)
    if spectra:
        Jd = J.toarray()
        # the backbone: rattler grains removed with their contacts (App. D.1)
        Jb = mx.backbone_jacobian(p, model, rat.rattler, geometry=cg).toarray()
        keep_t = np.ones(3 * p.n, bool)
        if kt == 0.0:
            keep_t[2::3] = False
        out.update(_spectrum_arrays(Jd, mass, "", keep_t if kt == 0.0 else None))
        out.update(_spectrum_arrays(Jb, mass, "nr_", keep_t & rat.dof_mask()))
    if hessian and kt > 0:
        for tag, stiff in (("hc_", "contact"), ("hl_", "literal")):
            H = mx.effective_hessian(p, model, stiffness=stiff).toarray()
            out.update(_spectrum_arrays(H, mass, tag, participation=False))
    if rigidity:
        from thesis_repro.analysis.rigidity import unjammed_message
        why = unjammed_message(p, model=model)
        out["jammed"] = np.bool_(why is None)
        if why is None:
            try:
                lr = linear_response(p, model, mass=mass, eigen=expansions,
                                     thesis=expansions and kt > 0)
            except ValueError as e:
                # the pinned solve found floppy modes that the jamming check did not (seen
                # once in 1,120 paper-scale points, N = 1024 near jamming): recorded, no G
                out["rigidity_error"] = np.str_(str(e))
            else:
                for k, v in lr.items():
                    out[k] = np.asarray(v)
        else:
            # below jamming (phi 0.83-0.84 at N = 1024 on some paths) there is no rigid
            # backbone and the linear response is undefined: the record says why, no G
            out["unjammed_reason"] = np.str_(why)
    if simulate and bool(out.get("jammed", True)):
        sim = simulated_rigidity(p, model, dgamma)
        out.update(G_sim=np.float64(sim.G), u_sim=sim.u_na, u_aff=sim.u_aff,
                   sim_iterations=np.int64(sim.iterations),
                   sim_contacts_changed=np.int64(sim.contacts_changed),
                   sim_residual=np.float64(sim.residual))
    if fields:
        out["positions"] = p.q.copy()
        out["diam"] = p.diam.copy()
        out["L"] = np.float64(p.L)
    else:
        for k in ("u_direct", "u_sim", "u_aff"):
            out.pop(k, None)
    return out


#: store unit of one analysis (one sample x one (phi, k_T/k_N) x one set of options)
SAMPLE_UNIT = "ch3_sample"


def sample_params(n, phi, kt, seed, opts: dict, increment, tol_intermediate, phis) -> dict:
    """Store parameters of the :func:`analyse` record of one grid point.

    Parameters
    ----------
    n : int
        Number of grains.
    phi : float
        Area fraction of the packing [dimensionless].
    kt : float
        k_T/k_N [dimensionless].
    seed : int
        Seed of the packing.
    opts : dict
        Options of :func:`analyse`.
    increment : float
        Compression increment Phi of the packing's path [dimensionless].
    tol_intermediate : float or None
        Force tolerance of the path's intermediate increments [k_N d^{3/2}] (None: F_Th).
    phis : sequence of float
        Area fractions of the packing's compression path [dimensionless].

    Returns
    -------
    dict
        The record's parameters.
    """
    d = dict(schema=SCHEMA if opts.get("spectra", True) else SCHEMA_NO_SPECTRA, n=int(n), phi=float(phi), kt=float(kt), seed=int(seed),
             opts={k: opts[k] for k in sorted(opts)},
             packing=dict(path_phis=sorted(float(p) for p in phis),
                          increment=float(increment),
                          tol_intermediate=None if tol_intermediate is None
                          else float(tol_intermediate)))
    if prep_relaxer(tol_intermediate) != "fire":
        d["packing"]["relaxer"] = prep_relaxer(tol_intermediate)
    return d


def _sample_status(rec: dict) -> dict:
    st = {}
    if "jammed" in rec:
        st["jammed"] = bool(rec["jammed"])
    for k in ("unjammed_reason", "rigidity_error"):
        if k in rec:
            st[k] = str(rec[k])
    if "residual" in rec:
        st["spectrum_residual"] = float(rec["residual"])
    if "sim_residual" in rec:
        st["sim_residual"] = float(rec["sim_residual"])
        st["converged"] = bool(float(rec["sim_residual"]) < F_TH)
    return st


def sample_unit(params: dict, packing: Packing):
    """Sweep unit: :func:`analyse` of one frictionless FB packing at one grid point.

    Parameters
    ----------
    params : dict
        :func:`sample_params` (``kt`` and the options ``opts`` are read).
    packing : Packing
        The frictionless FB packing.

    Returns
    -------
    UnitResult
        The arrays of :func:`analyse` and their status (spectrum and simulation residuals).
    """
    rec = analyse(packing, params["kt"], **params["opts"])
    return UnitResult(rec, status=_sample_status(rec))


def run(n: int, phis, kts, seeds, *, increment: float = 1e-2,
        tol_intermediate: float | None = 1e-10, store=None, workers: int | None = None,
        scheduler: str | None = None, progress: bool = False, path_phis=None,
        **opts) -> dict:
    """Run :func:`analyse` over a grid.

    Each grid point is one record ``ch3_sample`` of ``store`` (default
    :class:`~thesis_repro.store.records.Store`; parameters :func:`sample_params`), loaded when
    present; the missing ones are computed by :func:`sample_unit` on the executor of ``workers`` /
    ``scheduler`` (module docstring) from the stored packings (:func:`prepare_packings`, only
    for the samples whose record is absent).

    Parameters
    ----------
    n : int
        Number of grains.
    phis : sequence of float
        Area fractions [dimensionless].
    kts : sequence of float
        Values of k_T/k_N [dimensionless].
    seeds : iterable of int
        Seeds of the packings.
    increment : float
        Compression increment Phi of the area fraction [dimensionless].
    tol_intermediate : float or None
        Force tolerance of the intermediate increments [k_N d^{3/2}] (None: F_Th).
    store : Store, optional
        The result store.
    workers : int, optional
        Number of worker processes.
    scheduler : str, optional
        Dask scheduler address.
    progress : bool
        Show a progress bar.
    path_phis : sequence of float, optional
        Area fractions of the compression paths the packings come from [dimensionless]
        (default ``phis``); a superset of ``phis`` analyses some snapshots of longer paths.
    **opts
        Passed to :func:`analyse` (spectra, rigidity, simulate, hessian, dgamma, expansions,
        fields).

    Returns
    -------
    dict
        ``{(phi, kt, seed): dict of arrays}``.

    Raises
    ------
    NotComputedError
        If a record is missing and the store may not compute (``THESIS_REPRO_NO_COMPUTE``).
    RuntimeError
        If a grid point failed (the other points are stored first).
    """
    st = _store(store)
    phis = tuple(sorted(float(x) for x in phis))
    path = phis if path_phis is None else tuple(sorted(float(x) for x in path_phis))
    if not set(phis) <= set(path):
        raise ValueError(f"phis {phis} must be snapshots of the path path_phis {path}")
    grid = [(phi, float(kt), seed) for phi in phis for kt in kts for seed in seeds]
    points = [sample_params(n, phi, kt, seed, opts, increment, tol_intermediate, path)
              for phi, kt, seed in grid]
    pack_args = dict(increment=increment, tol_intermediate=tol_intermediate, store=st,
                     workers=workers, scheduler=scheduler, progress=progress)
    packs = {}
    if st.computing():
        # packings of the samples without a record, prepared together (in parallel over seeds)
        absent = sorted({seed for (_, _, seed), pt in zip(grid, points)
                         if not st.paths(SAMPLE_UNIT, unit_key(SAMPLE_UNIT, pt))[1].exists()})
        if absent:
            packs.update(prepare_packings(n, path, absent, **pack_args))

    def packing_of(pt):
        if (pt["seed"], pt["phi"]) not in packs:      # e.g. a corrupt record: its seed's path
            packs.update(prepare_packings(n, path, [pt["seed"]], **pack_args))
        return packs[(pt["seed"], pt["phi"])]

    res = run_sweep(sample_unit, points, name=SAMPLE_UNIT, store=st,
                    **executor_args(workers, scheduler), progress=bool(progress),
                    desc=f"ch3 N={n}", inputs=packing_of,
                    label=lambda p: f"{SAMPLE_UNIT} N={n} phi={p['phi']} kt={p['kt']:g} "
                                    f"seed={p['seed']} opts={opts}").raise_on_failure()
    return {g: rec.arrays for g, rec in zip(grid, res.records)}


# --- aggregation helpers ---------------------------------------------------------------------

def _same(a, b) -> bool:
    """Parameter equality up to round-off of a decimal literal (relative 1e-9; 0 only to 0)."""
    a, b = float(a), float(b)
    return abs(a - b) <= 1e-9 * max(abs(a), abs(b))


def pooled(samples: dict, phi, kt, key: str, prefix: str = "", included_only: bool = True):
    """A per-mode quantity pooled over seeds.

    Parameters
    ----------
    samples : dict
        ``{(phi, kt, seed): record}`` of :func:`run`.
    phi : float
        Area fraction [dimensionless].
    kt : float
        k_T/k_N [dimensionless].
    key : str
        Name of the per-mode array.
    prefix : str
        Prefix of the spectrum (``""``, ``"nr_"``, ``"hc_"``, ``"hl_"``).
    included_only : bool
        Keep only the included modes.

    Returns
    -------
    vals : list of ndarray
        Per seed (sorted) ``samples[(phi, kt, seed)][prefix + key]``.
    counts : list of int
        Per seed the number of modes (for DOS normalisation).
    """
    vals, counts = [], []
    for (ph, k, _s), rec in sorted(samples.items(), key=lambda x: x[0][2]):
        if not (_same(ph, phi) and _same(k, kt)):
            continue
        v = np.asarray(rec[prefix + key])
        if included_only:
            v = v[np.asarray(rec[prefix + "included"], bool)]
        vals.append(v)
        counts.append(int(rec[prefix + "nmodes"]))
    return vals, counts


def dos(samples: dict, phi, kt, prefix: str = ""):
    """D(omega) (Eq. 3.25) pooled over seeds on the thesis's bins.

    Parameters
    ----------
    samples : dict
        ``{(phi, kt, seed): record}`` of :func:`run`.
    phi : float
        Area fraction [dimensionless].
    kt : float
        k_T/k_N [dimensionless].
    prefix : str
        Prefix of the spectrum (``""``, ``"nr_"``, ``"hc_"``, ``"hl_"``).

    Returns
    -------
    centres : ndarray
        Bin centres omega [1/t0].
    D : ndarray
        The density of states [t0].

    Raises
    ------
    ValueError
        If there is no sample at (phi, kt).
    """
    from thesis_repro.analysis.modes import bin_centers, density_of_states, log_bin_edges
    om, cnt = pooled(samples, phi, kt, "omega", prefix)
    if not om:
        raise ValueError(f"no samples at phi={phi}, kt={kt}")
    e = log_bin_edges()
    return bin_centers(e), density_of_states(om, cnt, e)


def binned(samples: dict, phi, kt, key: str, prefix: str = ""):
    """Conditional average of a per-mode quantity (psi_t, psi_r, p) on the thesis's bins.

    Parameters
    ----------
    samples : dict
        ``{(phi, kt, seed): record}`` of :func:`run`.
    phi : float
        Area fraction [dimensionless].
    kt : float
        k_T/k_N [dimensionless].
    key : str
        Name of the per-mode array.
    prefix : str
        Prefix of the spectrum.

    Returns
    -------
    centres : ndarray
        Bin centres omega [1/t0].
    average : ndarray
        The average of ``key`` per bin.
    """
    from thesis_repro.analysis.modes import bin_centers, binned_average, log_bin_edges
    om, _ = pooled(samples, phi, kt, "omega", prefix)
    va, _ = pooled(samples, phi, kt, key, prefix)
    e = log_bin_edges()
    return bin_centers(e), binned_average(om, va, e)


def per_seed(samples: dict, phi, kt, key: str) -> np.ndarray:
    """Array over seeds (sorted) of a scalar result.

    Parameters
    ----------
    samples : dict
        ``{(phi, kt, seed): record}`` of :func:`run`.
    phi : float
        Area fraction [dimensionless].
    kt : float
        k_T/k_N [dimensionless].
    key : str
        Name of the scalar.

    Returns
    -------
    ndarray
        One value per seed; for a rigidity ``key`` the seeds whose packing is not jammed
        (``jammed = False``) or whose solve failed (``rigidity_error``) are left out.
    """
    return np.array([float(rec[key]) for (ph, k, s), rec in sorted(samples.items(),
                     key=lambda x: x[0][2]) if _same(ph, phi) and _same(k, kt)
                     and (key in rec or (bool(rec.get("jammed", True))
                                         and "rigidity_error" not in rec))])


# ---------------------------------------------------------------------------------------------
# The chapter's figures as study calls (chapters/ch3_hertz_jacobian_dos.py): one call per figure,
# every value a record of the store.

#: analysis options of the chapter's samples (the same records as validation and the paper run)
CHAPTER_OPTS = dict(spectra=True, rigidity=True, simulate=True, hessian=True)

#: Fig. 3.3: mode targets omega t0 per k_T/k_N (omega_R = (k_T/k_N)^{1/2}, 1.3e-2 and 1)
FIG33_KTS = (1e-8, 1e-4)


def analysis_blocks(scale: str) -> list[dict]:
    """The analyses of the main grid at ``scale``, one block per group of figures.

    Quick scale: one block, every option of :data:`CHAPTER_OPTS` at every point.  Paper scale
    (N = 1024): each option only where a figure draws it, since every option at every point
    costs ~18 CPU-h (docs/paper-scale.md):

    * ``spectra`` — phi = 0.90, k_T/k_N = 0 and every grid value: spectra of all modes and of
      the backbone and the direct G, without per-grain fields (Figs 3.4-3.7, D.1, D.2; claims
      C2-C6, C13);
    * ``hessian`` — phi = 0.90 at the k_T/k_N of Fig. 3.8: spectra of the effective Hessian of
      App. E in both readings (Fig. 3.8, C11);
    * ``expansion`` — phi = 0.90, k_T/k_N = 1e-8: G_NA by the eigen-expansion, its Region I / II
      parts (Fig. 3.13, C10);
    * ``rigidity`` — every phi, k_T/k_N = 0, the grid and the G_NA scan
      (:data:`thesis_repro.studies.scales.CH3_SCAN_KTS`): the direct G only, without per-grain
      fields (Figs 3.11, 3.12; C8, C9, C12).

    Parameters
    ----------
    scale : {"quick", "paper"}
        Scale of the grid.

    Returns
    -------
    list of dict
        ``name``, ``phis`` [dimensionless], ``kts`` [dimensionless] and ``opts`` (keyword
        arguments of :func:`analyse`) of each block.
    """
    P = parameters(scale)
    kts = (0.0,) + tuple(P["kts"])
    if scale == "quick":
        return [dict(name="all", phis=tuple(P["phis"]), kts=kts, opts=dict(CHAPTER_OPTS))]
    top = max(P["phis"])
    scan = tuple(k for k in _scales.CH3_SCAN_KTS if k not in kts)
    return [dict(name="spectra", phis=(top,), kts=kts,
                 opts=dict(spectra=True, rigidity=True, expansions=False, fields=False)),
            dict(name="hessian", phis=(top,), kts=tuple(_scales.FIGURES["fig_3_8"]["kts"]),
                 opts=dict(spectra=False, rigidity=False, hessian=True, fields=False)),
            dict(name="expansion", phis=(top,), kts=(1e-8,),
                 opts=dict(spectra=False, rigidity=True, expansions=True, fields=False)),
            dict(name="rigidity", phis=tuple(P["phis"]), kts=kts + scan,
                 opts=dict(spectra=False, rigidity=True, expansions=False, fields=False))]


def run_blocks(n: int, path_phis, seeds, blocks, *, increment: float,
               tol_intermediate: float | None, **kw) -> dict:
    """:func:`run` over each analysis block of ``blocks``, merged per grid point.

    Parameters
    ----------
    n : int
        Number of grains.
    path_phis : sequence of float
        Area fractions of the compression paths [dimensionless]; every block's ``phis`` are
        snapshots of them.
    seeds : iterable of int
        Seeds of the packings.
    blocks : list of dict
        ``phis``, ``kts`` and ``opts`` of each block (:func:`analysis_blocks`).
    increment : float
        Compression increment Phi [dimensionless].
    tol_intermediate : float or None
        Force tolerance of the intermediate increments [k_N d^{3/2}] (None: F_Th).
    **kw
        Passed to :func:`run` (store, workers, scheduler, progress).

    Returns
    -------
    dict
        ``{(phi, kt, seed): dict of arrays}``, the union of the blocks' records at each point
        (the quantities two blocks share are the same computation).
    """
    S: dict = {}
    for b in blocks:
        part = run(n, b["phis"], b["kts"], seeds, increment=increment,
                   tol_intermediate=tol_intermediate, path_phis=path_phis, **kw, **b["opts"])
        for key, rec in part.items():
            S.setdefault(key, {}).update(rec)
    return S


def small_blocks(scale: str) -> list[dict]:
    """The analyses of the ``small`` grid (N = 128 x 5 samples at the paper scale), one block
    per group of figures.

    * ``small`` — every phi, k_T/k_N = 0 and the grid: G by the direct solve, the
      eigen-expansion and the thesis's printed formulas, and by the simulated step strain of
      Eq. (3.18), without per-grain fields (Fig. 3.10, C7);
    * ``small_fields`` — phi = 0.90, k_T/k_N = 1e-4: the same with the displacement fields and
      the eigen-expansion (Figs 3.2, 3.9).

    At the quick scale the small grid is the main grid, and these are its one block.

    Parameters
    ----------
    scale : {"quick", "paper"}
        Scale of the grid.

    Returns
    -------
    list of dict
        As :func:`analysis_blocks`.
    """
    if scale == "quick":
        return analysis_blocks(scale)
    P = parameters(scale, "small")
    kts = (0.0,) + tuple(P["kts"])
    return [dict(name="small", phis=tuple(P["phis"]), kts=kts,
                 opts=dict(spectra=False, rigidity=True, simulate=True, expansions=True,
                           fields=False)),
            dict(name="small_fields", phis=(max(P["phis"]),), kts=(1e-4,),
                 opts=dict(spectra=False, rigidity=True, simulate=True, expansions=True,
                           fields=True))]


def block_samples(scale: str, which: str = "main", *, progress: bool = False,
                  workers: int | None = None, scheduler: str | None = None,
                  store=None) -> dict:
    """:func:`run_blocks` over the blocks of grid ``which`` at ``scale``: those of
    :func:`analysis_blocks` for the ``main`` grid, of :func:`small_blocks` for the ``small``
    one (N = 128 x 5 at the paper scale; the main grid's records at the quick scale).

    Parameters
    ----------
    scale : {"quick", "paper"}
        Scale of the grid.
    which : {"main", "small"}
        The grid (:func:`parameters`).
    progress : bool
        Show progress bars.
    workers : int, optional
        Number of worker processes.
    scheduler : str, optional
        Dask scheduler address.
    store : Store, optional
        The result store.

    Returns
    -------
    dict
        ``{(phi, kt, seed): dict of arrays}`` (:func:`run_blocks`).
    """
    if which not in ("main", "small"):
        raise ValueError(f"which must be 'main' or 'small', got {which!r}")
    P = parameters(scale, which)
    blocks = analysis_blocks(scale) if which == "main" else small_blocks(scale)
    return run_blocks(P["n"], P["phis"], P["seeds"], blocks,
                      increment=P["increment"], tol_intermediate=P["tol_intermediate"],
                      store=store, workers=workers, scheduler=scheduler, progress=progress)


def samples(scale: str, *, progress: bool = False):
    """Parameters and samples of the chapter at ``scale``.

    :func:`block_samples`: at the quick scale every option of :data:`CHAPTER_OPTS` (spectra,
    both rigidities, the simulated step strain of Eq. 3.18, the effective Hessian) at every
    point; at the paper scale each option only where a figure draws it.

    Parameters
    ----------
    scale : str
        ``"quick"`` or ``"paper"``.
    progress : bool
        Show a progress bar.

    Returns
    -------
    P : dict
        :func:`parameters` of the scale.
    S : dict
        ``{(phi, kt, seed): dict of arrays}``.
    """
    return parameters(scale), block_samples(scale, progress=progress)


def fig33_modes(scale: str) -> dict:
    """Right eigenvectors of M^{-1} J nearest omega t0 = (k_T/k_N)^{1/2}, 1.3e-2, 1 (Fig. 3.3).

    First seed, densest phi, k_T/k_N in :data:`FIG33_KTS`; the modes are one record of the store
    (unit ``ch3_fig33_modes``).

    Parameters
    ----------
    scale : str
        ``"quick"`` or ``"paper"``.

    Returns
    -------
    dict
        ``{"xy": (N, 2) positions folded into the box [d], kt: [(omega [1/t0], unit right
        eigenvector (N, 3))]}``.
    """
    from thesis_repro.store.cached import cached
    from thesis_repro.analysis import matrices as mx, modes as md

    P = parameters(scale)
    phi, seed = max(P["phis"]), P["seeds"][0]
    targets = {kt: (np.sqrt(kt), 1.3e-2, 1.0) for kt in FIG33_KTS}

    def selected():
        # the packing only when the modes are computed (a store of records alone suffices)
        packs = prepare_packings(P["n"], P["phis"], (seed,), increment=P["increment"],
                                 tol_intermediate=P["tol_intermediate"])
        p = with_friction(packs[(seed, phi)])
        out = {"xy": p.q[:, :2] % p.L}
        for kt, tg in targets.items():
            mo = md.eigenmodes(mx.jacobian(p, thesis_hertz(kt)), md.mass_vector(p))
            R, om = mo.unit_right(), mo.omega
            out[kt] = []
            for target in tg:
                n_ = int(np.nanargmin(np.abs(np.log(np.where(mo.included(), om, np.nan)
                                                    / target))))
                out[kt].append((float(om[n_]), R[:, n_].reshape(-1, 3)))
        return out

    modes = cached("ch3_fig33_modes",
                   {**sample_params(P["n"], phi, 0.0, seed, {}, P["increment"],
                                    P["tol_intermediate"], P["phis"]),
                    "targets": {f"{k:g}": v for k, v in targets.items()}, "positions": True},
                   selected)
    return modes


def step_strain_fields(S: dict, phi, kt, seed) -> dict:
    """Displacement fields of one sample's step strain (Fig. 3.2) [d per unit strain].

    Parameters
    ----------
    S : dict
        ``{(phi, kt, seed): record}`` of :func:`run` with ``simulate``.
    phi : float
        Area fraction [dimensionless].
    kt : float
        k_T/k_N [dimensionless].
    seed : int
        Seed of the sample.

    Returns
    -------
    dict
        ``xy`` positions in the box [d], ``affine`` dq/dgamma (y, 0, 0), ``nonaffine`` the
        simulated non-affine displacement with its mean removed, each ``(N, 3)``.
    """
    r = S[(phi, kt, seed)]
    un = r["u_sim"].reshape(-1, 3)
    return {"xy": r["positions"][:, :2] % float(r["L"]), "affine": r["u_aff"].reshape(-1, 3),
            "nonaffine": un - un.mean(0)}


def nonaffine_vs_modes(S: dict, phi, kt, seed) -> dict:
    """Both sides of Eq. (3.40) for one sample (Fig. 3.9) [d per unit strain].

    Parameters
    ----------
    S : dict
        ``{(phi, kt, seed): record}`` of :func:`run` with ``simulate`` and ``rigidity``.
    phi : float
        Area fraction [dimensionless].
    kt : float
        k_T/k_N [dimensionless].
    seed : int
        Seed of the sample.

    Returns
    -------
    dict
        ``u_sim``: the simulated non-affine displacement (Eqs. 3.12–3.13) in the centre-of-mass
        frame (grain masses m_i ~ d_i^2, the frame of the mode sum, whose translational zero modes
        are excluded); ``u_modes``: the mode sum of Eq. (3.40) with the Jacobian; ``rel``:
        ||u_sim - u_modes|| / ||u_modes||.
    """
    r = S[(phi, kt, seed)]
    n = len(r["diam"])
    u_sim = r["u_sim"].copy()
    m_i = np.repeat(r["diam"] ** 2, 3) * np.tile([1.0, 1.0, 0.5], n)
    for a in (0, 1):
        u_sim[a::3] -= np.sum(m_i[a::3] * u_sim[a::3]) / np.sum(m_i[a::3])
    u_eig = r["u_eigen"]
    return {"u_sim": u_sim, "u_modes": u_eig,
            "rel": float(np.linalg.norm(u_sim - u_eig) / np.linalg.norm(u_eig))}


def rigidity_table(S: dict, phis, kts, key: str, *, err: bool = False):
    """Mean over seeds of a rigidity [G*] per phi, for each k_T/k_N.

    Parameters
    ----------
    S : dict
        ``{(phi, kt, seed): record}`` of :func:`run`.
    phis : sequence of float
        Area fractions [dimensionless].
    kts : sequence of float
        Values of k_T/k_N [dimensionless].
    key : str
        The rigidity (e.g. ``"G_direct"``, ``"G_sim"``, ``"GNA_direct"``).
    err : bool
        Also return the standard error.

    Returns
    -------
    dict
        ``{kt: [mean(phi) ...]}`` [G*] over the jammed seeds (NaN where none is); with ``err``
        ``{kt: (means, standard errors)}``.
    """
    out = {}
    for kt in kts:
        v = [per_seed(S, ph, kt, key) for ph in phis]
        out[kt] = [float(x.mean()) if x.size else np.nan for x in v]
        if err:
            out[kt] = (out[kt], [float(x.std(ddof=1) / np.sqrt(len(x))) if x.size > 1
                                 else np.nan for x in v])
    return out


def rattler_counts(S: dict, phi, kt) -> dict:
    """Rattlers, excluded modes and the smallest participation ratio per sample (App. D).

    Parameters
    ----------
    S : dict
        ``{(phi, kt, seed): record}`` of :func:`run`.
    phi : float
        Area fraction [dimensionless].
    kt : float
        k_T/k_N [dimensionless].

    Returns
    -------
    dict
        Per sample (seed order of ``S``): ``rattlers`` (Z_Th = 2), ``excluded`` modes
        (lambda t0^2/m <= 1e-12) and ``p_min_N``, the smallest participation ratio p_n of the
        included modes in units of 1/N (Eq. D.2).
    """
    recs = [r for (ph, k, s), r in S.items() if ph == phi and k == kt]
    return {"rattlers": [int(r["rattler"].sum()) for r in recs],
            "excluded": [int((~r["included"]).sum()) for r in recs],
            "p_min_N": [float(np.min(r["p"][r["included"]])) * int(r["N"]) for r in recs]}


def hessian_readings(S: dict, phi, kt) -> dict:
    """How the two readings of the effective Hessian (App. E, Eq. E.2) compare with J.

    Parameters
    ----------
    S : dict
        ``{(phi, kt, seed): record}`` of :func:`run` with ``hessian``.
    phi : float
        Area fraction [dimensionless].
    kt : float
        k_T/k_N [dimensionless].

    Returns
    -------
    dict
        ``contact`` = max over samples of max |lambda_H - lambda| / max |lambda| (sorted
        eigenvalues, contact stiffnesses), ``literal`` = median omega_H / median omega of the
        literal-constant reading over the pooled included modes.
    """
    dl = max(np.abs(np.sort(r["hc_lam"]) - np.sort(r["lam"])).max() / np.abs(r["lam"]).max()
             for (ph, k, s), r in S.items() if ph == phi and k == kt)
    om = np.concatenate(pooled(S, phi, kt, "omega")[0])
    oh = np.concatenate(pooled(S, phi, kt, "omega", "hl_")[0])
    return {"contact": float(dl), "literal": float(np.median(oh) / np.median(om))}
