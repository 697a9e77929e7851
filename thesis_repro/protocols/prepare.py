"""Preparation and deformation protocols (Sec. 2.3, 3.2, 4.2; SPEC §2).

* :func:`random_start` — random positions at phi_ini = 0.6, overlaps removed by FIRE on the
  frictionless potential (Eq. 2.16).
* :func:`compress` — rescaling L and positions (Eqs. 2.14–2.15) in increments Phi, FIRE after
  each increment, snapshots at every requested phi on one path.
* :func:`switch_on_friction` — theta_i = 0, xi_T = 0 (Sec. 2.3.2).
* :func:`relax_damped` — damped dynamics with the model's dissipation until |F~| < F_Th;
  :func:`relax` chooses between it and FIRE with tangential history.
* :func:`step_strain` — affine shift x_i += Delta gamma y_i and image offset += Delta gamma L,
  xi_T untouched (SPEC §2).
"""
from __future__ import annotations

import math
import sys

import numpy as np

from thesis_repro.kernel.integrate import (
    F_TH, FireParams, NotConvergedError, RelaxStatus, _check_count, _check_dt, evaluate_forces,
    fire, velocity_verlet)
from thesis_repro.kernel.model import ContactModel
from thesis_repro.kernel.packing import Packing, check_phi, new_packing



def _progress(total, desc, enabled):
    if not enabled:
        return None
    try:
        from tqdm.auto import tqdm
    except ImportError:  # pragma: no cover - tqdm is a dependency
        return None
    return tqdm(total=total, desc=desc, file=sys.stderr, leave=False)


def random_start(n: int, model: ContactModel, *, seed=None, rng=None, phi_ini: float = 0.6,
                 tol: float = F_TH, max_iter: int = 1_000_000, skin: float = 0.3) -> Packing:
    """Random bidisperse packing at ``phi_ini`` with the overlaps removed by FIRE.

    The frictionless potential of ``model``'s normal law is minimised until every force is
    below ``tol`` (below jamming this means no overlap at all).  Sequential random insertion
    cannot reach phi = 0.6, hence FIRE (SPEC §2).

    Parameters
    ----------
    n : int
        Number of grains N (even).
    model : ContactModel
        Its frictionless normal law is minimised.
    seed : int, optional
        Seed of the positions.
    rng : numpy.random.Generator, optional
        Source of randomness (instead of ``seed``).
    phi_ini : float
        Area fraction of the start [dimensionless] (thesis: 0.6).
    tol : float
        Force threshold F_Th [k_N d^{3/2} for Hertz, k_N d for Hooke] (thesis: 1e-14).
    max_iter : int
        FIRE iteration cap.
    skin : float
        Verlet skin of the neighbor list [d].

    Returns
    -------
    Packing
        At rest, force-balanced.
    """
    p = new_packing(n, phi_ini, seed=seed, rng=rng, skin=skin)
    fire(p, model.frictionless(), tol, max_iter=max_iter, raise_on_failure=True)
    return p


def rescale_to(packing: Packing, phi_new: float) -> None:
    """Compress/expand affinely to area fraction ``phi_new`` (Eqs. 2.14–2.15), in place.

    Positions and the box side are scaled by (phi / phi_new)^{1/2}; diameters are unchanged.

    Parameters
    ----------
    packing : Packing
        State, changed in place.
    phi_new : float
        Target area fraction [dimensionless], in (0, 1).
    """
    phi_new = check_phi(phi_new, "phi_new")
    s = math.sqrt(packing.phi / phi_new)
    packing.L *= s
    packing.q[:, :2] *= s


def compress(packing: Packing, model: ContactModel, phis, *, increment: float = 1e-4,
             tol: float = F_TH, tol_intermediate: float | None = None,
             max_iter: int = 10_000_000, fire_params: FireParams = FireParams(),
             progress: bool = False, on_snapshot=None, on_increment=None,
             relaxer: str = "fire", relaxer_options: dict | None = None) -> dict:
    """Compress from the packing's current phi through every target in ``phis``.

    Parameters
    ----------
    packing : Packing
        Start configuration (modified in place), usually from :func:`random_start`.
    model : ContactModel
        Its frictionless part is used (preparation is frictionless, Sec. 2.3.1).
    phis : sequence of float
        Target area fractions [dimensionless], each above the current phi and below 1.
    increment : float
        Phi, the area-fraction increment [dimensionless] (thesis: 1e-4).
    tol : float
        F_Th for the snapshots [model force units].
    tol_intermediate : float, optional
        Looser threshold for the increments between snapshots [model force units] (a
        speed/accuracy knob; default: ``tol``).
    max_iter : int
        FIRE iteration cap per increment.
    fire_params : FireParams
        FIRE constants (thesis: dt_max = 0.1 t0).  A larger ``dt_max`` is a speed knob for
        the increments near jamming (phi ~ 0.83-0.845), where FIRE needs 1e5 iterations:
        measured at N = 128, Phi = 1e-3, tol_intermediate = 1e-10 (2 seeds),
        ``FireParams(dt_max=0.3)`` cut the CPU time 4-7x (16.0 -> 4.2 s, 21.9 -> 3.2 s) and
        gave a different but statistically similar phi = 0.90 snapshot (Z 4.77/4.73 vs
        4.89/4.81, G at k_T/k_N = 1 0.0619/0.0608 vs 0.0611/0.0584); at N = 1024 the whole
        path 0.6 -> 0.90 with eight snapshots took 2.0 CPU-min with dt_max = 0.3, while the
        thesis setting had not passed phi = 0.84 after 50 min wall.  Not the thesis setting.
    progress : bool
        Show a progress bar over the increments.
    on_snapshot : callable, optional
        Called as ``on_snapshot(phi, packing_copy, status)`` for each target.
    on_increment : callable, optional
        Called as ``on_increment(phi, status)`` after every increment's relaxation (snapshots
        included), e.g. to log the cost per phi range; it must not modify the packing.
    relaxer : {"fire", "fire+newton"}
        "fire" (default): the thesis's FIRE to the threshold after every increment (Sec. 2.3.1).
        "fire+newton": :func:`thesis_repro.protocols.relax.relax_frictionless` (harmonic FIRE below
        jamming for Hertz, FIRE to 1e-6 then Newton above), the same FB criterion; a different
        but statistically equivalent path (docs/relaxer-speed.md).
    relaxer_options : dict, optional
        Keyword arguments of :func:`thesis_repro.protocols.relax.relax_frictionless` for
        "fire+newton"; one :class:`thesis_repro.protocols.relax.NewtonCache` (the last Newton LU,
        reused for chord steps) serves the whole path unless ``cache`` is given.

    Returns
    -------
    dict
        ``{phi: (Packing, RelaxStatus)}`` with each snapshot a copy at force balance.

    Raises
    ------
    NotConvergedError
        If FIRE hits ``max_iter`` before reaching the threshold at some increment.
    """
    targets = sorted(check_phi(x, "phis") for x in np.atleast_1d(phis))
    if not targets:
        raise ValueError("phis must name at least one target area fraction")
    increment = float(increment)
    if not (math.isfinite(increment) and 0 < increment < 0.5):
        raise ValueError(f"increment must lie in (0, 0.5), got {increment}")
    tol = _check_dt(tol, "tol")
    tol_mid = tol if tol_intermediate is None else _check_dt(tol_intermediate, "tol_intermediate")
    phi0 = packing.phi
    if targets[0] <= phi0 * (1 - 1e-12):
        raise ValueError(f"phis must exceed the current phi = {phi0:.6f}, got {targets[0]}")
    from thesis_repro.protocols.relax import PREP_METHODS, relax_frictionless
    if relaxer not in PREP_METHODS:
        raise ValueError(f"relaxer must be one of {PREP_METHODS}, got {relaxer!r}")
    opts = dict(relaxer_options or {})
    if relaxer == "fire" and opts:
        raise ValueError("relaxer_options apply to relaxer='fire+newton' only")
    if relaxer != "fire":
        from thesis_repro.protocols.relax import NewtonCache
        opts.setdefault("cache", NewtonCache())
    free = model.frictionless()
    out = {}
    nsteps = sum(1 for _ in _schedule(phi0, targets, increment))
    bar = _progress(nsteps, f"compress N={packing.n}", progress)
    jammed = False
    for phi_new, is_target in _schedule(phi0, targets, increment):
        rescale_to(packing, phi_new)
        if relaxer == "fire":
            st = fire(packing, free, tol if is_target else tol_mid, max_iter=max_iter,
                      params=fire_params)
        else:
            st = relax_frictionless(packing, free, tol if is_target else tol_mid,
                                    method=relaxer, params=fire_params, max_iter=max_iter,
                                    jammed=jammed, **opts)
            # once Newton was needed the packing is jammed: the harmonic stage is skipped
            jammed = st.method.startswith("FIRE+Newton")
        if not st.converged:
            raise NotConvergedError(st)
        if on_increment is not None:
            on_increment(phi_new, st)
        if is_target:
            snap = packing.copy()
            out[phi_new] = (snap, st)
            if on_snapshot is not None:
                on_snapshot(phi_new, snap, st)
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    return out


def _schedule(phi0, targets, increment):
    """Area fractions phi0 + k Phi (snapped onto each target), flagged when a target."""
    k = 1
    t = 0
    while t < len(targets):
        phi = phi0 + k * increment
        if phi >= targets[t] - 1e-12:
            yield targets[t], True
            # continue the regular ladder above this target
            t += 1
            while t < len(targets) and targets[t] <= phi0 + k * increment + 1e-12:
                yield targets[t], True
                t += 1
        else:
            yield phi, False
        k += 1


def switch_on_friction(packing: Packing) -> None:
    """theta_i = 0 and xi_T = 0 for every contact, velocities zero (Sec. 2.3.2), in place.

    Parameters
    ----------
    packing : Packing
        State, changed in place.
    """
    packing.q[:, 2] = 0.0
    packing.v[:] = 0.0
    packing.contacts.clear_history()


def residual(packing: Packing, model: ContactModel) -> float:
    """max_i,alpha |F~_i^alpha| of the elastic force (velocities set to zero, state unchanged).

    Parameters
    ----------
    packing : Packing
        State (not changed).
    model : ContactModel
        Force law.

    Returns
    -------
    float
        [k_N d^{3/2} for Hertz, k_N d for Hooke].
    """
    F, _ = evaluate_forces(packing, model, v=np.zeros_like(packing.v), update=False)
    return float(np.max(np.abs(F))) if F.size else 0.0


def relax_damped(packing: Packing, model: ContactModel, tol: float = F_TH, *, dt: float = 0.01,
                 max_steps: int = 50_000_000, check_every: int = 100) -> RelaxStatus:
    """Damped dynamics (velocity Verlet with the model's dissipation) until |F~| < ``tol``.

    The criterion is on the elastic generalized force at zero velocity, checked every
    ``check_every`` steps; velocities are zeroed on exit.  This is the thesis's relaxation
    (Sec. 2.3.2, dt = 0.01 t0); it converges at a rate ~ lambda_min / eta and can be slow.

    Parameters
    ----------
    packing : Packing
        State, changed in place.
    model : ContactModel
        Force law.
    tol : float
        Force threshold F_Th [k_N d^{3/2} for Hertz, k_N d for Hooke] (thesis: 1e-14).
    dt : float
        Time step [t0] (thesis: 0.01).
    max_steps : int
        Step cap.
    check_every : int
        Steps between two force checks.

    Returns
    -------
    RelaxStatus
        Converged or not, with the residual reached.
    """
    dt, tol = _check_dt(dt), _check_dt(tol, "tol")
    max_steps = _check_count("max_steps", max_steps, 1)
    check_every = _check_count("check_every", check_every, 1)
    if not model.velocity_dependent:
        raise ValueError("relax_damped needs a dissipative model (damping='contact' or 'drag' "
                         "with eta > 0); use relax(..., method='fire') otherwise")
    steps = 0
    res = residual(packing, model)
    while res >= tol and steps < max_steps:
        k = min(check_every, max_steps - steps)
        velocity_verlet(packing, model, dt, k)
        steps += k
        res = residual(packing, model)
    packing.v[:] = 0.0
    return RelaxStatus(res < tol, steps, res, tol, "damped dynamics")


def relax(packing: Packing, model: ContactModel, tol: float = F_TH, *, method: str = "fire",
          raise_on_failure: bool = True, **kw) -> RelaxStatus:
    """Relax to the force-balanced state |F~_i^alpha| < tol by ``method``.

    ``method="damped"`` is the thesis's damped dynamics; ``"fire"`` is FIRE with tangential
    history (faster; same FB criterion).

    Parameters
    ----------
    packing : Packing
        State, changed in place.
    model : ContactModel
        Force law.
    tol : float
        Force threshold F_Th [k_N d^{3/2} for Hertz, k_N d for Hooke] (thesis: 1e-14).
    method : {"fire", "damped"}
        Relaxation method.
    raise_on_failure : bool
        Raise :class:`NotConvergedError` when the threshold is not reached.
    **kw
        Passed to :func:`relax_damped` or :func:`thesis_repro.kernel.integrate.fire` (caps, dt).

    Returns
    -------
    RelaxStatus
    """
    if method == "damped":
        st = relax_damped(packing, model, tol, **kw)
    elif method == "fire":
        st = fire(packing, model, tol, **kw)
    else:
        raise ValueError(f"method must be 'damped' or 'fire', got {method!r}")
    if raise_on_failure and not st.converged:
        raise NotConvergedError(st)
    return st


def step_strain(packing: Packing, dgamma: float) -> None:
    """Affine simple-shear step: x_i += dgamma y_i, offset += dgamma L, xi_T unchanged.

    Parameters
    ----------
    packing : Packing
        State, changed in place.
    dgamma : float
        Strain step Delta gamma [dimensionless] (finite; sign gives the direction).
    """
    try:
        dgamma = float(dgamma)
    except (TypeError, ValueError):
        raise ValueError(f"dgamma must be a number, got {dgamma!r}") from None
    if not math.isfinite(dgamma):
        raise ValueError(f"dgamma must be finite, got {dgamma}")
    packing.q[:, 0] += dgamma * packing.q[:, 1]
    packing.gamma += dgamma


def shear_stress(packing: Packing, model: ContactModel, *, symmetrized: bool = False) -> float:
    """Shear stress sigma_xy = -(1/L^2) sum_{i<j} f^x_ij r^y_ij (Eq. 3.16), or the symmetrized
    (sigma_xy + sigma_yx)/2 of Eq. (4.15) [force / length: k_N d^{1/2} for Hertz, k_N for Hooke].

    Parameters
    ----------
    packing : Packing
        State (not changed).
    model : ContactModel
        Force law.
    symmetrized : bool
        Eq. (4.15) instead of Eq. (3.16).

    Returns
    -------
    float
        [k_N d^{1/2} for Hertz, k_N for Hooke].
    """
    _, obs = evaluate_forces(packing, model, v=np.zeros_like(packing.v), update=False)
    return obs["sigma_sym"] if symmetrized else obs["sigma_xy"]


def prepare(n: int, phis, model: ContactModel, *, seed, increment: float = 1e-4,
            tol: float = F_TH, tol_intermediate: float | None = None, phi_ini: float = 0.6,
            relax_method: str = "damped", progress: bool = False, relaxer: str = "fire",
            **kw) -> dict:
    """Full preparation: random start, frictionless compression through ``phis``, friction
    switched on and relaxation to the FB state with ``model`` at each snapshot.

    ``relaxer`` is the relaxer of the compression increments (:func:`compress`); the thesis's
    is "fire".

    Parameters
    ----------
    n : int
        Number of grains N (even).
    phis : sequence of float
        Target area fractions [dimensionless].
    model : ContactModel
        The frictional model of the FB states (its frictionless part compresses).
    seed : int
        Seed of the random start.
    increment : float
        Area-fraction increment Phi [dimensionless] (thesis: 1e-4).
    tol : float
        Force threshold F_Th [k_N d^{3/2} for Hertz, k_N d for Hooke] (thesis: 1e-14).
    tol_intermediate : float, optional
        Looser threshold between snapshots [same units as ``tol``] (see :func:`compress`).
    phi_ini : float
        Area fraction of the random start [dimensionless].
    relax_method : {"damped", "fire"}
        Relaxation after friction is switched on (damped dynamics for a dissipative model, as
        in the thesis; FIRE otherwise).
    progress : bool
        Show a progress bar of the compression.
    relaxer : {"fire", "fire+newton"}
        Relaxer of the compression increments (:func:`compress`).
    **kw
        Passed to :func:`compress`.

    Returns
    -------
    dict
        ``{phi: Packing}`` of force-balanced frictional packings.
    """
    p = random_start(n, model, seed=seed, phi_ini=phi_ini, tol=tol)
    snaps = compress(p, model, phis, increment=increment, tol=tol,
                     tol_intermediate=tol_intermediate, progress=progress, relaxer=relaxer,
                     **kw)
    out = {}
    for phi, (snap, _st) in snaps.items():
        if model.frictional:
            switch_on_friction(snap)
            method = relax_method if model.velocity_dependent else "fire"
            relax(snap, model, tol, method=method)
        out[phi] = snap
    return out
