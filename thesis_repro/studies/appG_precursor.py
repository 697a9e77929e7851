"""Precursor analysis of plastic events: lambda_min(gamma) on the approach to gamma_c (Sec. 4.4,
Fig. 4.3, App. G; SPEC §5 C16).

A saddle-node bifurcation of a smooth energy landscape (e.g. frictionless Hertz grains, whose
contact stiffness (3/2) k_N xi_N^{1/2} vanishes as a contact opens) makes the lowest Hessian
eigenvalue vanish as

    lambda_min(gamma) ~ A (gamma_c - gamma)^{1/2}          (gamma -> gamma_c-),

and g - g_reg ~ -(gamma_c - gamma)^{-1/2}.  The thesis reports that the harmonic frictional model of
Chapter 4 shows *no* such precursor: lambda_min stays finite and jumps at gamma_c.

This module

* locates an event by decimal refinement with a *stress-drop magnitude* criterion
  (:func:`refine_event`): a step is plastic if sigma(gamma + delta) - sigma(gamma) < -sigma_drop.
  (The plain criterion sigma decreasing, SPEC §2, also fires on the smooth softening branch just
  before a saddle node, where g < 0; a threshold far above |g| delta and far below the event's
  drop separates the two.)
* relaxes states at prescribed distances s = gamma_c - gamma below the event
  (:func:`approach_states`), and
* fits lambda_min = A s^beta (:func:`fit_power`) and the saddle-node form lambda_min^2 =
  a (gamma_c* - gamma) with gamma_c* free (:func:`fit_sqrt_law`).

Strains are dimensionless, stresses in k_N (Hooke) or k_N d^{1/2} (Hertz), eigenvalues in the units
of the Hessian (k_N, resp. k_N d^{1/2}).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from thesis_repro.protocols.aqs import Event
from thesis_repro.analysis.contacts import contact_keys
from thesis_repro.analysis.matrices import hessian
from thesis_repro.analysis.rigidity import lambda_min, rigidity as _rigidity
from thesis_repro.kernel.integrate import evaluate_forces
from thesis_repro.kernel.model import ContactModel
from thesis_repro.protocols.prepare import F_TH, step_strain
from thesis_repro.protocols.relax import relax_to_fb
from thesis_repro.studies.scales import log_grid

__all__ = ["StateObs", "observe", "RefinedEvent", "refine_event", "approach_states",
           "fit_power", "fit_sqrt_law", "fit_power_corrected", "StudySpec", "study_specs",
           "PRECURSOR_UNIT", "precursor_params", "precursor_study"]


@dataclass
class StateObs:
    """Observables of one FB state: gamma, sigma (Eq. 4.15), lambda_min, g (Hessian solve).

    Attributes
    ----------
    gamma : float
        Strain [dimensionless].
    sigma : float
        Symmetrized shear stress (Eq. 4.15) [k_N d^{1/2} for Hertz, k_N for harmonic].
    lambda_min : float
        Smallest non-zero Hessian eigenvalue [k_N d^{1/2} for Hertz, k_N for harmonic].
    g : float
        Rigidity (Eq. 4.42) [k_N d^{1/2} for Hertz, k_N for harmonic]; NaN when not evaluated.
    residual : float
        max |F~| [k_N d^{3/2} for Hertz, k_N d for harmonic].
    """

    gamma: float
    sigma: float
    lambda_min: float
    g: float
    residual: float


def observe(p, model: ContactModel, *, rigidity: bool = True) -> StateObs:
    """sigma (Eq. 4.15), lambda_min of the Hessian (dense eigh), g (Eq. 4.42, sparse solve).

    Parameters
    ----------
    p : Packing
        FB state (not changed).
    model : ContactModel
        Force law.
    rigidity : bool
        Also solve for g (else NaN).

    Returns
    -------
    StateObs
    """
    F, obs = evaluate_forces(p, model, v=np.zeros_like(p.v), update=False)
    H = hessian(p, model)
    lam = lambda_min(p, model, method="dense", H=H)
    g = _rigidity(p, model, matrix="hessian", stress="sym", M=H).G if rigidity else math.nan
    return StateObs(float(p.gamma), float(obs["sigma_sym"]), lam, float(g),
                    float(np.abs(F).max()))


@dataclass
class RefinedEvent:
    """Result of :func:`refine_event`.

    Attributes
    ----------
    minus, plus : Packing
        States at gamma_c- and gamma_c+ = gamma_c- + dgamma_th.
    obs_minus, obs_plus : StateObs
        Their observables.
    path : list of StateObs
        The accepted states (start state first).
    states : list of Packing
        The accepted Packings (same order as ``path``).
    trials : int
        Number of relaxations.
    sigma_drop : float
        Stress-drop threshold used [k_N d^{1/2} for Hertz, k_N for harmonic].
    """

    minus: object
    plus: object
    obs_minus: StateObs
    obs_plus: StateObs
    path: list = field(default_factory=list)
    states: list = field(default_factory=list)
    trials: int = 0
    sigma_drop: float = math.nan

    @property
    def gamma_c(self) -> float:
        """Mid-point of the bracket (gamma_c-, gamma_c+] [dimensionless]."""
        return 0.5 * (self.minus.gamma + self.plus.gamma)


def _check_pos(name, v):
    if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
    return float(v)


def refine_event(p_start, model: ContactModel, dgamma: float, sigma_drop: float, *,
                 dgamma_th: float = 1e-8, tol: float = F_TH, relaxer: str = "fire+newton",
                 max_trials: int = 2000) -> RefinedEvent:
    """Decimal refinement (SPEC §2, App. G) of an event known to lie in (gamma_0, gamma_0 + dgamma].

    Parameters
    ----------
    p_start : Packing
        FB state at gamma_0 before the event (not modified).
    model : ContactModel
        Force law (frictionless Hertz control or the Chapter 4 harmonic model).
    dgamma : float
        Width of the step that contained the event [dimensionless] (> 0).
    sigma_drop : float
        Stress-drop threshold (> 0) [stress units]: a step is plastic when sigma falls by more.
    dgamma_th : float
        Final resolution Delta gamma_Th [dimensionless]; dgamma / dgamma_th must be a power of
        ten.
    tol : float
        Force threshold F_Th of the relaxations [k_N d^{3/2} for Hertz, k_N d for harmonic].
    relaxer : str
        One of ``relaxers.METHODS``.
    max_trials : int
        Cap on relaxations; RuntimeError with the current strain when exceeded.

    Returns
    -------
    RefinedEvent
    """
    dgamma = _check_pos("dgamma", dgamma)
    sigma_drop = _check_pos("sigma_drop", sigma_drop)
    dgamma_th = _check_pos("dgamma_th", dgamma_th)
    k = round(math.log10(dgamma / dgamma_th))
    if k < 1 or abs(dgamma / dgamma_th - 10.0 ** k) > 1e-6 * 10.0 ** k:
        raise ValueError("dgamma / dgamma_th must be 10^k with k >= 1, got "
                         f"dgamma={dgamma}, dgamma_th={dgamma_th}")
    cur = p_start.copy()
    ob = observe(cur, model)
    path = [ob]
    states = [cur]
    step = dgamma / 10.0
    end = cur.gamma + dgamma
    trials = 0
    while True:
        if trials >= max_trials:
            raise RuntimeError(f"refine_event: {max_trials} trials at gamma = {cur.gamma:.12g}")
        trial = cur.copy()
        step_strain(trial, step)
        st = relax_to_fb(trial, model, tol, method=relaxer)
        trials += 1
        if not st.converged:
            raise RuntimeError(f"relaxation failed at gamma = {trial.gamma:.12g}: {st}")
        ot = observe(trial, model)
        if ot.sigma - ob.sigma < -sigma_drop:
            if step <= dgamma_th * (1 + 1e-9):
                return RefinedEvent(cur, trial, ob, ot, path, states, trials, sigma_drop)
            end = cur.gamma + step
            step /= 10.0
            continue
        if trial.gamma > end + 0.5 * step:
            raise NoDropInBracket(f"no drop > {sigma_drop:.3e} in the bracket ending at "
                                  f"{end:.12g}")
        cur, ob = trial, ot
        path.append(ob)
        states.append(cur)


def approach_states(event: RefinedEvent, model: ContactModel, distances, *,
                    tol: float = F_TH, relaxer: str = "fire+newton") -> list:
    """Relax states at gamma_c - s (gamma_c = mid-point of the event's bracket) for each s.

    Each target is reached by one step strain from the accepted refinement state just below it
    (the decimal path stays in the pre-event basin, which narrows as the saddle node nears: a
    single large affine step from far below can land in the post-event basin).  Each new state
    is checked to lie on the pre-event branch: its stress may not fall below that of the path
    state it started from by more than the event's ``sigma_drop``.

    Parameters
    ----------
    event : RefinedEvent
        From :func:`refine_event`.
    model : ContactModel
        Force law (frictionless Hertz control or the Chapter 4 harmonic model).
    distances : sequence of float
        s > 0 [dimensionless] with gamma_c - s above the start of the refinement path.
    tol : float
        Force threshold F_Th of the relaxations [k_N d^{3/2} for Hertz, k_N d for harmonic].
    relaxer : str
        One of ``relaxers.METHODS``.

    Returns
    -------
    list of StateObs, ordered by increasing gamma.
    """
    s = np.sort(np.asarray(distances, float))[::-1]
    if s.size == 0 or np.any(~np.isfinite(s)) or np.any(s <= 0):
        raise ValueError("distances must be finite and > 0")
    gc = event.gamma_c
    g_path = np.array([o.gamma for o in event.path])
    if gc - s[0] < g_path[0]:
        raise ValueError(f"gamma_c - max(distances) = {gc - s[0]} lies below the refinement "
                         f"path start {g_path[0]}")
    out = []
    for si in s:
        target = gc - si
        k = int(np.searchsorted(g_path, target, side="right") - 1)
        base = event.states[k]
        cur = base.copy()
        if target - cur.gamma > 0:
            step_strain(cur, target - cur.gamma)
            st = relax_to_fb(cur, model, tol, method=relaxer)
            if not st.converged:
                raise RuntimeError(f"relaxation failed at gamma_c - {si:g}: {st}")
        o = observe(cur, model)
        if o.sigma < event.path[k].sigma - event.sigma_drop:
            raise RuntimeError(f"state at gamma_c - {si:g} left the pre-event branch "
                               f"(sigma {o.sigma:.6e} < {event.path[k].sigma:.6e} - drop)")
        out.append(o)
    return out


def fit_power(s, lam):
    """Least-squares fit log lambda = log A + beta log s.

    Parameters
    ----------
    s : array_like
        Distances gamma_c - gamma > 0 [dimensionless].
    lam : array_like
        lambda_min > 0 at those strains [k_N d^{1/2} for Hertz, k_N for harmonic].

    Returns
    -------
    dict
        ``beta`` [dimensionless], ``beta_err`` (1 sigma from the residual scatter), ``A`` [units
        of lam], ``rms`` (of log residuals), ``n``.
    """
    s = np.asarray(s, float)
    lam = np.asarray(lam, float)
    ok = (s > 0) & (lam > 0)
    x, y = np.log(s[ok]), np.log(lam[ok])
    if x.size < 3:
        raise ValueError(f"need at least 3 points with s > 0 and lambda > 0, got {x.size}")
    X = np.stack([np.ones_like(x), x], axis=1)
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    res = y - X @ coef
    dof = max(x.size - 2, 1)
    s2 = float(res @ res) / dof
    cov = s2 * np.linalg.inv(X.T @ X)
    return dict(beta=float(coef[1]), beta_err=float(math.sqrt(cov[1, 1])),
                A=float(math.exp(coef[0])), rms=float(math.sqrt(s2)), n=int(x.size))


def fit_sqrt_law(gamma, lam):
    """Fit lambda^2 = a (gamma_c* - gamma) (linear least squares in gamma).

    Parameters
    ----------
    gamma : array_like
        Strains below the event [dimensionless].
    lam : array_like
        lambda_min at those strains [k_N d^{1/2} for Hertz, k_N for harmonic].

    Returns
    -------
    dict
        ``a`` [units of lam^2], ``gamma_c`` (the extrapolated gamma_c*) [dimensionless],
        ``rel_rms`` (rms residual of lambda^2 / max lambda^2).
    """
    g = np.asarray(gamma, float)
    y = np.asarray(lam, float) ** 2
    if g.size < 3:
        raise ValueError("need at least 3 points")
    g0 = g.mean()
    X = np.stack([np.ones_like(g), g - g0], axis=1)
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    res = y - X @ coef
    a = -coef[1]
    return dict(a=float(a), gamma_c=float(g0 + coef[0] / a) if a != 0 else math.nan,
                rel_rms=float(np.sqrt(np.mean(res ** 2)) / y.max()))


def fit_power_corrected(s, lam):
    """Fit log lambda = log A + beta log s + B s^{1/2}: the power law with the leading
    O(s^{1/2}) relative correction of the saddle-node normal form (lambda = A s^{1/2}
    (1 + B s^{1/2} + ...), log(1 + x) ~ x).

    Parameters
    ----------
    s : array_like
        Distances gamma_c - gamma > 0 [dimensionless].
    lam : array_like
        lambda_min > 0 at those strains [k_N d^{1/2} for Hertz, k_N for harmonic].

    Returns
    -------
    dict
        ``beta``, ``beta_err``, ``A``, ``B``, ``rms``, ``n``.
    """
    s = np.asarray(s, float)
    lam = np.asarray(lam, float)
    ok = (s > 0) & (lam > 0)
    x, y = np.log(s[ok]), np.log(lam[ok])
    if x.size < 4:
        raise ValueError(f"need at least 4 points with s > 0 and lambda > 0, got {x.size}")
    X = np.stack([np.ones_like(x), x, np.sqrt(s[ok])], axis=1)
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    res = y - X @ coef
    s2 = float(res @ res) / max(x.size - 3, 1)
    cov = s2 * np.linalg.inv(X.T @ X)
    return dict(beta=float(coef[1]), beta_err=float(math.sqrt(cov[1, 1])),
                A=float(math.exp(coef[0])), B=float(coef[2]), rms=float(math.sqrt(s2)),
                n=int(x.size))


# ----------------------------------------------------------------------------------------------
# studies shared by chapters/appG_no_precursor_eigenvalue.py and the validation (store records)
#: distances s = gamma_c - gamma of the approach states: 10^{-k/4}, 1e-4 >= s >= 1e-9 (they
#: enter the store key, so they are built the same on every CPU: scales.log_grid)
APPROACH_S = log_grid(1e-4, 1e-9, 21)


@dataclass(frozen=True)
class StudySpec:
    """Parameters of a precursor study (see :func:`precursor_study`).

    Attributes
    ----------
    kind : {"hertz0", "harmonic"}
        Frictionless Hertz control or the Chapter 4 harmonic model.
    n : int
        Number of grains N.
    seed : int
        Seed of the packing.
    scan_step : float
        Delta gamma of the coarse scan [dimensionless].
    scan_max : float
        Coarse scan range [0, scan_max] [dimensionless] (harmonic: that of the cached run).
    dgamma_th : float
        Final resolution of the refinement [dimensionless].
    """

    kind: str             # "hertz0" (frictionless Hertz control) or "harmonic" (Chapter 4)
    n: int
    seed: int
    scan_step: float      # Delta gamma of the coarse scan
    scan_max: float       # coarse scan range [0, scan_max] (hertz0; harmonic: the cached run)
    dgamma_th: float      # final resolution of the refinement


def study_specs(scale: str = "quick") -> dict:
    """quick (= paper for this appendix): Hertz N = 64 seed 2 scanned with Delta gamma = 1e-3 to
    0.05; harmonic N = 128 seed 1 (the Chapter 4 run, its largest drop below
    :data:`EVENT_WINDOW`); both refined to 1e-10 (Fig. G.3).

    Parameters
    ----------
    scale : {"quick", "paper"}
        Scale of the run (both give the same specs).

    Returns
    -------
    dict of str -> StudySpec
        Keyed by ``kind``.
    """
    if scale not in ("quick", "paper"):
        raise ValueError(f"scale must be 'quick' or 'paper', got {scale!r}")
    from thesis_repro.studies.ch4_aqs import quick_spec
    q = quick_spec(scale)
    return {"hertz0": StudySpec("hertz0", 64, 2, 1e-3, 0.05, 1e-10),
            "harmonic": StudySpec("harmonic", q.n, q.seed, q.dgamma_in,
                                  min(q.gamma_max, EVENT_WINDOW), 1e-10)}


def _obs_arrays(prefix, obs):
    return {prefix + k: np.array([getattr(o, k) for o in obs], float)
            for k in ("gamma", "sigma", "lambda_min", "g", "residual")}


#: store unit of the precursor studies
PRECURSOR_UNIT = "ch4_precursor"

#: strain range [dimensionless] in which App. G takes the harmonic run's largest drop, at both
#: scales (the quick run's range): a branch refined from the run's first event follows the
#: coarse run there (C15), while far along the paper run (gamma ~ 0.43) the refined branches
#: part from it and the thesis's criterion stalls on them
EVENT_WINDOW = 0.046

#: how many of the harmonic run's largest drops the study tries, largest first
HARMONIC_TRIES = 5


class NoDropInBracket(RuntimeError):
    """The refined path passed the end of the bracket without the stress drop."""

#: the refinement's drop threshold as a fraction of the coarse run's largest stress drop
DROP_FRACTION = 0.1


def precursor_params(spec: StudySpec) -> dict:
    """Store parameters of one precursor study: the fields of ``spec``, the approach distances
    :data:`APPROACH_S`, the drop fraction and the force threshold F_Th.

    Parameters
    ----------
    spec : StudySpec
        The study.

    Returns
    -------
    dict

    Raises
    ------
    ValueError
        If ``spec.kind`` is not "hertz0" or "harmonic".
    """
    if not isinstance(spec, StudySpec):
        raise ValueError(f"spec must be a StudySpec, got {type(spec).__name__}")
    if spec.kind not in ("hertz0", "harmonic"):
        raise ValueError(f"spec.kind must be 'hertz0' or 'harmonic', got {spec.kind!r}")
    return dict(kind=spec.kind, n=int(spec.n), seed=int(spec.seed),
                scan_step=float(spec.scan_step), scan_max=float(spec.scan_max),
                dgamma_th=float(spec.dgamma_th), approach_s=[float(x) for x in APPROACH_S],
                drop_fraction=DROP_FRACTION, tol=F_TH)


def precursor_study(spec: StudySpec, *, force: bool = False, store=None) -> dict:
    """Locate the largest stress drop of a run, refine it to ``spec.dgamma_th`` and relax states
    at gamma_c - s for s in :data:`APPROACH_S` (above the refinement start).

    One study is one record of the result store (unit :data:`PRECURSOR_UNIT`, parameters
    :func:`precursor_params`): computed once, loaded afterwards.

    Event selection: the step with the largest stress drop of the coarse run (hertz0: own scan
    with step ``scan_step`` to ``scan_max`` from the FB start packing of ch4_runs.start_packing;
    harmonic: the stored Chapter 4 run ch4_runs.coarse_run).  The drop threshold of the
    refinement is :data:`DROP_FRACTION` = 1/10 of that drop: far above the smooth stress change
    |g| Delta gamma of the refined steps (<= 1e-4) and far below the event itself.

    Parameters
    ----------
    spec : StudySpec
        The study (:func:`study_specs`).
    force : bool
        Recompute and overwrite the record even when it is stored.
    store : Store, optional
        Result store; default ``Store()`` (``THESIS_REPRO_RESULTS`` or ``./results``).

    Returns
    -------
    dict of arrays: scan_* (gamma, sigma, lambda_min), path_* and app_* (gamma, sigma,
    lambda_min, g, residual), ``s`` (distances of the approach states to gamma_c), and 0-d
    arrays gamma_minus, gamma_plus, gamma_c, sigma_drop, coarse_drop, lambda_minus,
    lambda_plus, g_minus, g_plus, sigma_minus, sigma_plus, created, broken, trials, dgamma_th.
    Stresses and eigenvalues in the units of the model (module docstring).

    Raises
    ------
    NotComputedError
        If the record is missing (or ``force``) and ``THESIS_REPRO_NO_COMPUTE`` is set.
    RuntimeError
        If the coarse run has no stress drop or a relaxation fails.
    """
    from thesis_repro.store.records import Store
    st = store if store is not None else Store()
    return dict(st.get_or_compute(PRECURSOR_UNIT, precursor_params(spec), _precursor_unit,
                                  recompute=force).arrays)


def _precursor_unit(params: dict):
    """Compute the study of :func:`precursor_study` for the parameters of
    :func:`precursor_params`; returns a :class:`~thesis_repro.store.records.UnitResult`."""
    from thesis_repro.protocols import aqs
    from thesis_repro.studies import ch4_aqs as runs
    from thesis_repro.store.records import UnitResult
    kind, tol = params["kind"], params["tol"]
    model = runs.model_for(kind)
    out = {}
    if kind == "hertz0":
        p = runs.start_packing("hertz0", params["n"], params["seed"])
        states, obs = [p.copy()], [observe(p, model, rigidity=False)]
        nsteps = int(round(params["scan_max"] / params["scan_step"]))
        for _ in range(nsteps):
            step_strain(p, params["scan_step"])
            st = relax_to_fb(p, model, tol)
            if not st.converged:
                raise RuntimeError(f"scan relaxation failed at gamma = {p.gamma}: {st}")
            states.append(p.copy())
            obs.append(observe(p, model, rigidity=False))
        sig = np.array([o.sigma for o in obs])
        k = int(np.argmin(np.diff(sig)))
        start, dgamma, drop = states[k], params["scan_step"], -float(np.diff(sig)[k])
        out.update({f"scan_{a}": v for a, v in _obs_arrays("", obs).items()
                    if a in ("gamma", "sigma", "lambda_min")})
    else:                                                   # "harmonic" (precursor_params)
        c = runs.coarse_run("harmonic", params["n"], params["seed"], params["scan_max"])
        drops = np.array([Event.of(e).drop for e in c.events])
        R = c.records
        out.update(scan_gamma=R["gamma"], scan_sigma=R["sigma"], scan_lambda_min=R["lambda_min"])
        if not drops.size or not drops.max() > 0:
            raise RuntimeError(f"no stress drop in the coarse run of {params}")
        # the largest drop that a path ten times finer from gamma_c- reproduces in its bracket:
        # the tangential history depends on the step, so far along a long run (gamma ~ 0.43 at
        # the paper scale) the finer path can pass the coarse step's drop by; such events are
        # skipped, largest first, and recorded
        skipped = []
        for rank, k in enumerate(np.argsort(-drops)[:HARMONIC_TRIES]):
            e = c.events[int(k)]
            dgamma = 10.0 ** round(math.log10(Event.of(e).width))
            try:
                ev = refine_event(aqs.unpack_state(e, "minus_"), model, dgamma,
                                  params["drop_fraction"] * float(drops[k]),
                                  dgamma_th=params["dgamma_th"])
            except NoDropInBracket:
                skipped.append(Event.of(e).gamma_minus)
                continue
            drop = float(drops[k])
            break
        else:
            raise RuntimeError(f"none of the {HARMONIC_TRIES} largest drops of the coarse run is "
                               f"reproduced by a refined path (gamma_c- = {skipped})")
        out.update(event_rank=np.array(rank), skipped_gamma=np.array(skipped, float))
    if kind == "hertz0":
        if not drop > 0:
            raise RuntimeError(f"no stress drop in the coarse run of {params}")
        ev = refine_event(start, model, dgamma, params["drop_fraction"] * drop,
                          dgamma_th=params["dgamma_th"])
    frac = params["drop_fraction"]
    approach = np.asarray(params["approach_s"], float)
    s = approach[ev.gamma_c - approach > ev.path[0].gamma]
    app = approach_states(ev, model, s)
    km, kp = contact_keys(ev.minus), contact_keys(ev.plus)
    out.update(_obs_arrays("path_", ev.path))
    out.update(_obs_arrays("app_", app))
    out["s"] = ev.gamma_c - out["app_gamma"]
    om, op = ev.obs_minus, ev.obs_plus
    out.update({k: np.array(v, float) for k, v in dict(
        gamma_minus=ev.minus.gamma, gamma_plus=ev.plus.gamma, gamma_c=ev.gamma_c,
        sigma_drop=frac * drop, coarse_drop=drop, lambda_minus=om.lambda_min,
        lambda_plus=op.lambda_min, g_minus=om.g, g_plus=op.g, sigma_minus=om.sigma,
        sigma_plus=op.sigma, created=len(np.setdiff1d(kp, km)),
        broken=len(np.setdiff1d(km, kp)), trials=ev.trials, dgamma_th=params["dgamma_th"]).items()})
    residual = float(max(np.max(out["path_residual"]), np.max(out["app_residual"], initial=0.0)))
    return UnitResult(arrays=out, status=dict(converged=bool(residual < tol), residual=residual,
                                              tol=tol, trials=int(ev.trials)))
