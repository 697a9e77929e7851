"""Athermal quasistatic shear with plastic-event detection and decimal backtracking (Sec. 4.2,
4.4, App. G; SPEC §2).

Each step: affine step strain Delta gamma (x_i += Delta gamma y_i, offset += Delta gamma L, xi_T
unchanged), relaxation to |F~_i^alpha| < F_Th, analysis (stress of Eq. 4.15, theory g of
Eqs. 4.42–4.48, lambda_min, Err of Eq. F.1).  A step is *plastic* if

    sigma(gamma) - sigma(gamma - Delta gamma) < 0    or    g(gamma - Delta gamma) - g(gamma) > g_drop

with g the theory rigidity (sparse solve with the Hessian) of the accepted states and
g_drop = 1e-2 k_N.  On a plastic step with Delta gamma > Delta gamma_Th the state before the step is
restored, the step is divided by 10 and the strain advances with the smaller step until the event is
found again (if the end of the coarse step is reached without it, the coarser step resumes);
at Delta gamma_Th the plastic step is accepted and recorded as an event (states at gamma_c- and
gamma_c+, contacts created and broken), and the step returns to Delta gamma_in.

That is the thesis's criterion (``AQSConfig.plastic_criterion = "thesis"``, the default).  An
opt-in alternative, ``"rearrangement"`` (NOT the thesis's protocol), counts a stress decrease as
plastic only if the contact network changed during the step; see :func:`is_plastic`.

Resumable: :func:`run_aqs` with ``checkpoint=path`` writes the complete driver state (packing,
neighbor list, backtracking stack, records, events) atomically every ``checkpoint_every`` accepted
steps and at exit; a later call with the same path continues from the last accepted state and
produces bit-for-bit the same records as an uninterrupted run (tests/test_aqs.py).
"""
from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass, field, replace
from typing import NamedTuple

import numpy as np

from thesis_repro.analysis import rigidity as rg
from thesis_repro.analysis._threads import blas_threads
from thesis_repro.analysis.contacts import active_dofs, contact_geometry, contact_keys, err_f1
from thesis_repro.analysis.matrices import linear_response_terms
from thesis_repro.kernel.integrate import evaluate_forces
from thesis_repro.kernel.model import ContactModel
from thesis_repro.kernel.atomic import load_arrays, save_arrays
from thesis_repro.kernel.packing import Packing, packing_arrays, packing_from_arrays
from thesis_repro.protocols.prepare import F_TH, step_strain
from thesis_repro.protocols.relax import METHODS, relax_to_fb

__all__ = ["AQSConfig", "AQSResult", "run_aqs", "analyze_state", "RECORD_FIELDS",
           "pack_state", "unpack_state", "DriverState", "is_plastic", "PLASTIC_CRITERIA", "config_params"]

#: Allowed values of ``AQSConfig.plastic_criterion`` ("thesis" = Sec. 4.2 / SPEC §2, the default).
PLASTIC_CRITERIA = ("thesis", "rearrangement")

RECORD_FIELDS = ("gamma", "dgamma", "sigma", "sigma_xy", "g_sim", "g_th", "g_th_eig",
                 "g_th_jac", "g_A", "g_NA", "sigma_th", "lambda_min", "contacts", "created",
                 "broken", "affine_broken", "reset", "err", "residual", "relax_iters", "event", "energy", "jh_diff")


@dataclass(frozen=True)
class AQSConfig:
    """Parameters of an AQS run (strains dimensionless, forces in k_N d).

    Attributes
    ----------
    dgamma_in : float
        Initial strain step Delta gamma_in [dimensionless] (thesis 1e-4).
    dgamma_th : float
        Backtracking floor Delta gamma_Th [dimensionless] (1e-4 ... 1e-10, a power-of-ten
        fraction of ``dgamma_in``; Sec. 4.2, App. G).
    gamma_max : float
        Final strain [dimensionless].
    tol : float
        Force threshold F_Th of every relaxation [k_N d].
    relaxer : str
        One of ``relaxers.METHODS``.
    g_drop : float
        Rigidity-drop criterion [k_N] (condition (ii) of Sec. 4.4; thesis 1e-2).
    eig_expansion : bool
        Also evaluate g by the eigen-expansion (dense, small N).
    jacobian_g : bool
        Also evaluate g with the exact kernel Jacobian.
    lambda_method : {"auto", "dense", "shift-invert"}
        How lambda_min of the Hessian is found.
    max_steps : int
        Cap on trial steps.
    plastic_criterion : {"thesis", "rearrangement"}
        Which steps count as plastic (see Notes).
    stall_trials : int or None
        Stop the run (``finished`` False, ``meta["stalled_at"]`` the strain reached) when this
        many consecutive trial steps have advanced the accepted strain by less than
        ``dgamma_in`` in all.  A resolved event costs a few tens of trials; on a smooth branch
        of negative rigidity the thesis's criterion refines every step to Delta gamma_Th
        (Notes), which at Delta gamma_Th = 1e-8 takes ~5e4 trials per Delta gamma_in.  None
        (default): no such cap, only ``max_steps``.
    max_events : int or None
        Stop the run once this many plastic events are recorded (``finished`` True,
        ``meta["stopped_at_event"]`` the strain of the last gamma_c+): a run that is wanted for
        its first event(s) only, whose strain is not known beforehand.  None (default): run to
        ``gamma_max``.

    Notes
    -----
    ``plastic_criterion``: "thesis" (default) | "rearrangement".  "thesis" is the criterion of the
    thesis (Sec. 4.4, conditions (i) sigma decrease, (ii) G drop > 1e-2 k_N; backtracking of
    Sec. 4.2 and App. G; SPEC §2).  "rearrangement" is an opt-in alternative that is NOT the
    thesis's protocol: a stress decrease is plastic only if the set of touching contacts changed
    during the step (contacts created or broken between the accepted state and the trial
    state); the g-drop condition is unchanged.  Argument: a plastic event is a rearrangement
    (the thesis itself "verif[ies] the creation and annihilation of contacting pairs at the
    stress drop points", Sec. 4.4, Fig. 4.8), while on a smooth, stable branch with slightly
    negative rigidity (g < 0, lambda_min > 0, no contact change) the thesis's condition (i)
    flags every step, so every step is refined to Delta gamma_Th: the N = 128 paper-scale run
    (seed 1, Delta gamma_Th = 1e-8) stalls at gamma = 0.3127 under "thesis" and reaches
    gamma = 0.5 under "rearrangement" (45 events, 7,165 trials, 146 CPU-s on one core; README).
    Contacts opened by the affine step and closed again by the relaxation (their tangential
    history reset by the kernel) do not count as a change, so their stress drops (the
    history-reset cascades) are accepted as elastic steps at the current step size.  See
    :func:`is_plastic`.  The criterion is part of the config, so it is stored in checkpoints and
    a run cannot be resumed or extended under another criterion; :func:`config_params` gives
    store parameters that omit it for the default.
    """

    dgamma_in: float = 1e-4
    dgamma_th: float = 1e-4
    gamma_max: float = 0.02
    tol: float = F_TH
    relaxer: str = "fire+newton"
    g_drop: float = 1e-2
    eig_expansion: bool = False
    jacobian_g: bool = True
    lambda_method: str = "auto"
    max_steps: int = 1_000_000
    plastic_criterion: str = "thesis"
    stall_trials: int | None = None
    max_events: int | None = None

    def __post_init__(self):
        for name in ("dgamma_in", "dgamma_th", "gamma_max", "tol", "g_drop"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
        ratio = self.dgamma_in / self.dgamma_th
        k = round(math.log10(ratio)) if ratio >= 1 else -1
        if k < 0 or abs(ratio - 10.0 ** k) > 1e-9 * ratio:
            raise ValueError("dgamma_th must be dgamma_in / 10^k with k >= 0, got "
                             f"dgamma_in={self.dgamma_in}, dgamma_th={self.dgamma_th}")
        if self.relaxer not in METHODS:
            raise ValueError(f"relaxer must be one of {METHODS}, got {self.relaxer!r}")
        if self.lambda_method not in ("auto", "dense", "shift-invert"):
            raise ValueError("lambda_method must be 'auto', 'dense' or 'shift-invert'")
        if self.plastic_criterion not in PLASTIC_CRITERIA:
            raise ValueError(f"plastic_criterion must be one of {PLASTIC_CRITERIA}, got "
                             f"{self.plastic_criterion!r}")
        if self.stall_trials is not None and (isinstance(self.stall_trials, bool)
                                              or not isinstance(self.stall_trials, int)
                                              or self.stall_trials < 1):
            raise ValueError(f"stall_trials must be None or an integer >= 1, got "
                             f"{self.stall_trials!r}")
        if self.max_events is not None and (isinstance(self.max_events, bool)
                                            or not isinstance(self.max_events, int)
                                            or self.max_events < 1):
            raise ValueError(f"max_events must be None or an integer >= 1, got "
                             f"{self.max_events!r}")

    @property
    def levels(self) -> int:
        """Number of backtracking levels k, dgamma_th = dgamma_in / 10^k."""
        return int(round(math.log10(self.dgamma_in / self.dgamma_th)))


@dataclass
class AQSResult:
    """Records of the accepted states (arrays keyed by RECORD_FIELDS), events, final packing.

    Attributes
    ----------
    records : dict of str -> ndarray
        One array per field of :data:`RECORD_FIELDS` over the accepted states (strains
        dimensionless, stresses and rigidities [k_N], forces [k_N d]).
    events : list of dict
        Plastic events (see :func:`run_aqs`).
    packing : Packing
        The last accepted state.
    config : AQSConfig
        The run's configuration.
    finished : bool
        True when ``config.gamma_max`` was reached, or ``config.max_events`` events recorded.
    trials : int
        Trial steps taken (accepted and rejected).
    meta : dict
        Run information (the checkpoint path).
    """

    records: dict
    events: list
    packing: Packing
    config: AQSConfig
    finished: bool
    trials: int = 0
    meta: dict = field(default_factory=dict)


def config_params(config: AQSConfig) -> dict:
    """``dataclasses.asdict(config)`` without ``plastic_criterion`` when it is the default
    "thesis" and without ``stall_trials`` / ``max_events`` when they are None, for result-store
    parameters: a key computed from it for a default config equals the key of the layout before
    the options existed, so stored default runs stay valid.  (The checkpoints of run_aqs store the full
    config.)

    Parameters
    ----------
    config : AQSConfig
        The configuration.

    Returns
    -------
    dict
    """
    if not isinstance(config, AQSConfig):
        raise ValueError("config must be an AQSConfig")
    d = asdict(config)
    if d["plastic_criterion"] == "thesis":
        del d["plastic_criterion"]
    for opt in ("stall_trials", "max_events"):
        if d[opt] is None:
            del d[opt]
    return d


def is_plastic(sigma_prev: float, sigma: float, g_prev: float, g: float, g_drop: float,
               created: int, broken: int, criterion: str = "thesis") -> bool:
    """Plastic-step decision of the AQS driver (thesis Sec. 4.4 conditions (i)/(ii), used by the
    backtracking of Sec. 4.2 and App. G; SPEC §2), or the opt-in "rearrangement" variant.

    Parameters
    ----------
    sigma_prev, sigma : float
        Shear stress (Eq. 4.15) [k_N / d] of the accepted state at gamma - Delta gamma and of the
        trial state at gamma.
    g_prev, g : float
        Theory rigidity (Eqs. 4.42–4.48, Hessian solve) [k_N] of the same two states.
    g_drop : float
        Rigidity-drop threshold [k_N] (> 0).
    created, broken : int
        Number of touching contacts (pair keys i N + j) present in the trial state but not in the
        accepted one, and vice versa (the counts the driver records).  A contact opened by the
        affine step and closed again by the relaxation (tangential history reset by the kernel)
        is in both key sets and counts as *no* change.
    criterion : {"thesis", "rearrangement"}
        "thesis": plastic if sigma - sigma_prev < 0 or g_prev - g > g_drop (the thesis's
        protocol).  "rearrangement" (opt-in, NOT the thesis's protocol): plastic if
        (sigma - sigma_prev < 0 and created + broken > 0) or g_prev - g > g_drop; a plastic event
        is a rearrangement of the contact network, and a stress decrease on a smooth stable
        branch with g < 0 (no contact change) is elastic.

    Returns
    -------
    bool

    Raises
    ------
    ValueError
        If ``criterion`` is not one of PLASTIC_CRITERIA or a count is negative.
    """
    if criterion not in PLASTIC_CRITERIA:
        raise ValueError(f"criterion must be one of {PLASTIC_CRITERIA}, got {criterion!r}")
    if created < 0 or broken < 0:
        raise ValueError(f"created and broken must be >= 0, got {created}, {broken}")
    g_dropped = bool(g_prev - g > g_drop)
    decrease = bool(sigma - sigma_prev < 0)
    if criterion == "thesis":
        return decrease or g_dropped
    return (decrease and created + broken > 0) or g_dropped


# ----------------------------------------------------------------------------------------------
#: the one Packing serialiser (:func:`thesis_repro.kernel.packing.packing_arrays`), under the names
#: the chapters use for event states (``unpack_state(event, "minus_")``)
pack_state = packing_arrays
unpack_state = packing_from_arrays


def analyze_state(p: Packing, model: ContactModel, config: AQSConfig, *,
                  jacobian_factor=None) -> dict:
    """Observables of one FB state: sigma, theory g (Hessian solve; optionally eigen-expansion
    and exact-Jacobian solve), lambda_min, Err, contacts, residual, and max |J - H|.

    The contact geometry is computed once and shared; the Hessian assembled for the g solve is
    the one handed to lambda_min, the Jacobian assembled for g_J the one compared with H.
    Factorizations are shared too: lambda_min's shift-invert LU of H + 1e-6 I (active block)
    is the approximate inverse that the Hessian g solve refines, and ``jacobian_factor`` (the
    last Newton LU of the relaxation, :func:`thesis_repro.protocols.relax.newton_polish`) the one the
    Jacobian g solve refines (:func:`thesis_repro.analysis.rigidity.solve_pinned`; a fresh LU whenever the
    refinement does not reach the residual of a direct solve), so g equals the directly solved
    value to round-off.

    Parameters
    ----------
    p : Packing
        FB state (not changed).
    model : ContactModel
        Force law (Chapter 4: harmonic).
    config : AQSConfig
        Which optional observables to evaluate and how lambda_min is found.
    jacobian_factor : object, optional
        The relaxation's last Newton factorization (with ``.dofs`` and ``.solve``).

    Returns
    -------
    dict
        ``sigma``, ``sigma_xy`` (Eqs. 4.15, 3.16) [k_N], ``energy`` [k_N d^2], ``g_th``,
        ``g_A``, ``g_NA``, ``g_th_eig``, ``g_th_jac`` [k_N], ``residual`` [k_N d], ``err``
        (Eq. F.1) [dimensionless], ``lambda_min`` [k_N], ``jh_diff`` [k_N]; NaN where not
        evaluated.
    """
    F, obs = evaluate_forces(p, model, v=np.zeros_like(p.v), update=False)
    geom = contact_geometry(p, model)
    terms = linear_response_terms(p, model, matrix="hessian", stress="sym", geometry=geom)
    H = terms.M
    dofs = active_dofs(p, model, geometry=geom)
    lam, solver = rg.lambda_min(p, model, method=config.lambda_method, H=H, dofs=dofs,
                                 return_solver=True)
    rh = rg.rigidity(p, model, matrix="hessian", stress="sym", method="solve", dofs=dofs,
                     approx=solver, terms=terms)
    out = dict(sigma=obs["sigma_sym"], sigma_xy=obs["sigma_xy"], energy=obs["energy"],
               g_th=rh.G, g_A=rh.G_A, g_NA=rh.G_NA,
               residual=float(np.abs(F).max()), err=err_f1(p, model, geometry=geom),
               lambda_min=lam, g_th_eig=np.nan, g_th_jac=np.nan, jh_diff=np.nan)
    if config.eig_expansion:
        out["g_th_eig"] = rg.rigidity(p, model, matrix="hessian", stress="sym", method="eig",
                                      dofs=dofs, terms=terms).G
    if config.jacobian_g:
        approx = None
        if jacobian_factor is not None and np.array_equal(jacobian_factor.dofs, dofs):
            approx = jacobian_factor.solve
        rj = rg.rigidity(p, model, matrix="jacobian", stress="sym", method="solve",
                         dofs=dofs, geometry=geom, approx=approx)
        out["g_th_jac"] = rj.G
        out["jh_diff"] = float(abs(rj.M - H).max())
    return out


def history_resets(before: Packing, after: Packing) -> int:
    """Contacts touching in both states whose tangential history was restarted in between.

    A contact that opens for a moment (during the affine step or an overshoot of the relaxer)
    has xi_T reset to zero by the kernel and re-accumulates from the re-closing.  Detected when
    |xi_after - xi_before| > |xi_before| / 2 while |xi_before| exceeds 10 times the net relative
    displacement of the contact point over the step (|Delta r_ij| + |Delta l_i + Delta l_j|):
    a continuous history cannot change by more than the (path) displacement.

    Parameters
    ----------
    before, after : Packing
        The accepted state and the state after the step.

    Returns
    -------
    int
        Number of contacts with a restarted history.
    """
    def table(p):
        c = p.contacts
        m = c.touch.astype(bool)
        return c.pi[m] * p.n + c.pj[m], c.xi[m]
    ka, xa = table(before)
    kb, xb = table(after)
    common, ia, ib = np.intersect1d(ka, kb, return_indices=True)
    if common.size == 0:
        return 0
    i, j = common // before.n, common % before.n
    from thesis_repro.kernel.geometry import pair_separation
    bx, by, _ = pair_separation(before.q, i, j, before.L, before.gamma)
    ax, ay, _ = pair_separation(after.q, i, j, after.L, after.gamma)
    disp = np.hypot(ax - bx, ay - by) + np.abs(after.q[i, 2] - before.q[i, 2]
                                               + after.q[j, 2] - before.q[j, 2])
    na = np.hypot(xa[ia, 0], xa[ia, 1])
    dx = np.hypot(xb[ib, 0] - xa[ia, 0], xb[ib, 1] - xa[ia, 1])
    return int(np.sum((dx > 0.5 * na) & (na > 10 * disp)))


@dataclass
class DriverState:
    """Everything :func:`run_aqs` needs to continue a run (what its checkpoint holds).

    Attributes
    ----------
    packing : Packing
        The last accepted state.
    prev : dict
        Its observables (:func:`analyze_state`).
    levels : list of (float, float)
        Backtracking stack: (step Delta gamma, strain at which the level ends); the first level
        is (Delta gamma_in, inf).
    trials : int
        Trial steps so far (capped by ``AQSConfig.max_steps``).
    prev_keys : ndarray of int64
        Contact keys i N + j of the last accepted state.
    records : dict of str -> list of float
        One value per accepted state for each of RECORD_FIELDS.
    events : list of dict
        Plastic events (:func:`_event_record`).
    config : AQSConfig
    """

    packing: Packing
    prev: dict
    levels: list
    trials: int
    prev_keys: np.ndarray
    records: dict
    events: list
    config: AQSConfig

    @classmethod
    def start(cls, packing: Packing, model: ContactModel, config: AQSConfig) -> "DriverState":
        """State at the start packing: its observables are the first record.

        Parameters
        ----------
        packing : Packing
            The start packing (copied).
        model : ContactModel
            The contact model of the run.
        config : AQSConfig
            The run's configuration.

        Returns
        -------
        DriverState
            The state before the first trial step.
        """
        p = packing.copy()
        ob = analyze_state(p, model, config)
        row = dict(ob, gamma=p.gamma, dgamma=np.nan, g_sim=np.nan, sigma_th=np.nan,
                   contacts=len(contact_keys(p)), created=0, broken=0, affine_broken=0,
                   reset=0, relax_iters=0, event=0)
        rec = {k: [float(row[k])] for k in RECORD_FIELDS}
        return cls(p, ob, [(config.dgamma_in, math.inf)], 0, contact_keys(p), rec, [],
                   config)

    def to_arrays(self) -> dict:
        """The checkpoint's arrays.

        Returns
        -------
        dict
            Keys ``cur_*`` packing, ``prev_obs``, ``levels``, ``counters``, ``prev_keys``,
            ``rec_<field>``, ``n_events``, ``ev<e>_<key>``, ``config``.
        """
        arrays = dict(packing_arrays(self.packing, "cur_"))
        arrays["prev_obs"] = np.array(json.dumps(self.prev))
        arrays["levels"] = np.array(self.levels, float).reshape(-1, 2)
        arrays["counters"] = np.array([self.trials], np.int64)
        arrays["prev_keys"] = self.prev_keys
        for k in RECORD_FIELDS:
            arrays["rec_" + k] = np.array(self.records[k], float)
        arrays["n_events"] = np.array(len(self.events))
        for e, ev in enumerate(self.events):
            for k, v in ev.items():
                arrays[f"ev{e}_{k}"] = v
        arrays["config"] = np.array(json.dumps(asdict(self.config)))
        return arrays

    @classmethod
    def from_arrays(cls, d: dict) -> "DriverState":
        """Inverse of :meth:`to_arrays`.

        Parameters
        ----------
        d : dict
            The arrays of :meth:`to_arrays` (or of a checkpoint file).

        Returns
        -------
        DriverState
            The state.
        """
        events = []
        for e in range(int(d["n_events"])):
            pre = f"ev{e}_"
            events.append({k[len(pre):]: np.array(v) for k, v in d.items() if k.startswith(pre)})
        return cls(packing=packing_from_arrays(d, "cur_"), prev=json.loads(str(d["prev_obs"])),
                   levels=[tuple(x) for x in d["levels"]], trials=int(d["counters"][0]),
                   prev_keys=np.array(d["prev_keys"], np.int64),
                   records={k: list(d["rec_" + k]) for k in RECORD_FIELDS}, events=events,
                   config=AQSConfig(**json.loads(str(d["config"]))))

    def save(self, path) -> None:
        """Write the checkpoint ``path`` atomically.

        Written with :func:`thesis_repro.kernel.atomic.save_arrays`.

        Parameters
        ----------
        path : str or Path
            The checkpoint file.
        """
        save_arrays(path, self.to_arrays())

    @classmethod
    def load(cls, path) -> "DriverState":
        """Read a checkpoint written by :meth:`save`.

        Parameters
        ----------
        path : str or Path
            The checkpoint file.

        Returns
        -------
        DriverState
            The state.
        """
        return cls.from_arrays(load_arrays(path))

    def step(self, model: ContactModel) -> float | None:
        """One trial step of the current level.

        If the step was plastic above Delta gamma_Th a finer level is pushed instead (Sec. 4.2,
        App. G: the strain then advances with the smaller step until the event is found again, or
        the end of the coarse step is reached).

        Parameters
        ----------
        model : ContactModel
            The contact model of the run.

        Returns
        -------
        float or None
            The accepted Delta gamma [dimensionless], or None when a finer level was pushed.

        Raises
        ------
        RuntimeError
            If the relaxation after the strain step does not reach the force tolerance.
        """
        config, p, levels = self.config, self.packing, self.levels
        step, _ = levels[-1]
        trial = p.copy()
        step_strain(trial, step)
        # contacts opened by the affine step itself: the kernel resets their history at the
        # first evaluation of the relaxation (a protocol effect, recorded per step)
        aff_broken = len(np.setdiff1d(self.prev_keys, contact_keys(trial)))
        rs = relax_to_fb(trial, model, config.tol, method=config.relaxer)
        self.trials += 1
        if not rs.converged:
            raise RuntimeError(f"relaxation failed at gamma = {trial.gamma:.10g}: {rs}")
        ob = analyze_state(trial, model, config,
                           jacobian_factor=getattr(rs, "jacobian_factor", None))
        prev = self.prev
        keys = contact_keys(trial)
        created = np.setdiff1d(keys, self.prev_keys)
        broken = np.setdiff1d(self.prev_keys, keys)
        plastic = is_plastic(prev["sigma"], ob["sigma"], prev["g_th"], ob["g_th"],
                             config.g_drop, len(created), len(broken), config.plastic_criterion)
        if plastic and step > config.dgamma_th * (1 + 1e-9):
            levels.append((step / 10.0, p.gamma + step))
            return None
        row = dict(ob, gamma=trial.gamma, dgamma=step,
                   g_sim=(ob["sigma"] - prev["sigma"]) / step,
                   sigma_th=rg.sigma_theory(prev["sigma"], prev["g_th"], step),
                   contacts=len(keys), created=len(created), broken=len(broken),
                   affine_broken=aff_broken, reset=history_resets(p, trial),
                   relax_iters=rs.iterations, event=int(plastic))
        for k in RECORD_FIELDS:
            self.records[k].append(float(row[k]))
        if plastic:
            self.events.append(_event_record(p, trial, prev, ob, created, broken))
            del levels[1:]
        self.packing, self.prev, self.prev_keys = trial, ob, keys
        if not plastic:
            while len(levels) > 1 and trial.gamma >= levels[-1][1] - 0.5 * levels[-1][0]:
                levels.pop()
        return step


def _event_record(before: Packing, after: Packing, ob, oa, created, broken):
    ev = packing_arrays(before, "minus_")
    ev.update(packing_arrays(after, "plus_"))
    ev["scalars"] = np.array([before.gamma, after.gamma, ob["sigma"], oa["sigma"], ob["g_th"],
                              oa["g_th"], ob["lambda_min"], oa["lambda_min"]])
    ev["created"] = created
    ev["broken"] = broken
    return ev


EVENT_SCALARS = ("gamma_minus", "gamma_plus", "sigma_minus", "sigma_plus", "g_minus", "g_plus",
                 "lambda_minus", "lambda_plus")


class Event(NamedTuple):
    """Named view of the ``scalars`` of a stored event (the order of :data:`EVENT_SCALARS`).

    gamma_c- is the last state before the drop (``*_minus``), gamma_c+ the first after it
    (``*_plus``).  ``Event.of(ev)`` reads an event dict as the run stores it.

    Attributes
    ----------
    gamma_minus, gamma_plus : float
        Strain gamma at gamma_c- and gamma_c+ [dimensionless].
    sigma_minus, sigma_plus : float
        Shear stress sigma [k_N] (Eq. 4.51 convention of the run).
    g_minus, g_plus : float
        The theoretical rigidity g_th [k_N] (Eq. 4.49).
    lambda_minus, lambda_plus : float
        The lowest non-zero eigenvalue lambda_min [k_N] of the Hessian (Eq. 4.20).
    """

    gamma_minus: float
    gamma_plus: float
    sigma_minus: float
    sigma_plus: float
    g_minus: float
    g_plus: float
    lambda_minus: float
    lambda_plus: float

    @classmethod
    def of(cls, ev) -> "Event":
        """The named scalars of one event dict.

        Parameters
        ----------
        ev : dict
            An event as the run stores it (``ev["scalars"]``, 8 values).

        Returns
        -------
        Event
            The named scalars.

        Raises
        ------
        ValueError
            If ``ev["scalars"]`` does not hold 8 values.
        """
        sc = np.asarray(ev["scalars"], float)
        if sc.shape != (len(EVENT_SCALARS),):
            raise ValueError(f"ev['scalars'] must hold {len(EVENT_SCALARS)} values "
                             f"{EVENT_SCALARS}, got shape {sc.shape}")
        return cls(*(float(x) for x in sc))

    @property
    def drop(self) -> float:
        """Stress drop sigma(gamma_c-) - sigma(gamma_c+) [k_N] (positive for a drop)."""
        return self.sigma_minus - self.sigma_plus

    @property
    def width(self) -> float:
        """Strain bracket gamma_c+ - gamma_c- of the event [dimensionless]."""
        return self.gamma_plus - self.gamma_minus


def run_aqs(packing: Packing, model: ContactModel, config: AQSConfig = AQSConfig(), *,
            checkpoint: str | None = None, checkpoint_every: int = 50,
            stop_after: int | None = None, progress: bool = False,
            extend_from: str | None = None) -> AQSResult:
    """Athermal quasistatic shear from ``packing`` (an FB state) to ``config.gamma_max``.

    Parameters
    ----------
    packing : Packing
        Start state (not modified; copied).
    model : ContactModel
        Interaction (Chapter 4: ``thesis_harmonic(1.0)``).
    config : AQSConfig
        Steps, floor, threshold and criterion of the run.
    checkpoint : str, optional
        Path of an npz checkpoint.  If it exists the run resumes from it (``packing`` is then
        ignored; the stored config must equal ``config``); it is rewritten atomically every
        ``checkpoint_every`` accepted steps and at exit.
    checkpoint_every : int
        Accepted steps between two checkpoint writes.
    stop_after : int, optional
        Stop after this many accepted steps *in this call* (to test resuming).
    extend_from : str, optional
        Checkpoint of a run whose config differs from ``config`` only by a smaller (or equal)
        ``gamma_max``.  Used when ``checkpoint`` does not exist yet: the run continues from that
        run's last accepted state and driver state (backtracking levels included), so the result
        equals an uninterrupted run to ``config.gamma_max`` bit for bit (tests/test_aqs.py); the
        file ``extend_from`` is only read.
    progress : bool
        tqdm progress bar over strain.

    Returns
    -------
    AQSResult
        ``records[field]`` arrays over accepted states (index 0 = the start state, with NaN for
        quantities that need a previous state); ``events`` a list of dicts with the states at
        gamma_c- (``minus_*``) and gamma_c+ (``plus_*``), ``scalars`` (EVENT_SCALARS) and the
        contact keys i N + j ``created`` / ``broken``.
    """
    if not isinstance(config, AQSConfig):
        raise ValueError("config must be an AQSConfig")
    from thesis_repro.kernel.guards import check_packing
    check_packing(packing)
    checkpoint_every = int(checkpoint_every)
    if checkpoint_every < 1:
        raise ValueError("checkpoint_every must be >= 1")
    if checkpoint is not None and os.path.exists(checkpoint):
        st = DriverState.load(checkpoint)
        if st.config != config:
            raise ValueError(f"checkpoint {checkpoint} was written with a different config: "
                             f"{st.config} != {config}")
    elif extend_from is not None:
        st = DriverState.load(extend_from)
        old = st.config
        if replace(old, gamma_max=config.gamma_max) != config or old.gamma_max > config.gamma_max:
            raise ValueError(f"extend_from {extend_from} must hold a run whose config differs "
                             f"only by a gamma_max <= {config.gamma_max}: {old} vs {config}")
        st.config = config
    else:
        st = DriverState.start(packing, model, config)
    accepted_here = 0
    bar = None
    if progress:
        from tqdm.auto import tqdm
        bar = tqdm(total=config.gamma_max, initial=st.packing.gamma, desc="AQS", leave=False)
    finished = False
    stalled_at = stopped_at_event = None
    # strain and trial count when the strain last advanced by dgamma_in (stall_trials); a
    # resumed run starts counting afresh
    mark_gamma, mark_trials = st.packing.gamma, st.trials
    try:
        with blas_threads(1):
            while True:
                if st.packing.gamma >= config.gamma_max - 0.5 * config.dgamma_th:
                    finished = True
                    break
                if config.max_events is not None and len(st.events) >= config.max_events:
                    finished = True
                    stopped_at_event = float(st.packing.gamma)
                    break
                if st.trials >= config.max_steps:
                    break
                if st.packing.gamma - mark_gamma >= config.dgamma_in * (1 - 1e-9):
                    mark_gamma, mark_trials = st.packing.gamma, st.trials
                elif (config.stall_trials is not None
                      and st.trials - mark_trials >= config.stall_trials):
                    stalled_at = float(st.packing.gamma)
                    break
                if stop_after is not None and accepted_here >= stop_after:
                    break
                step = st.step(model)
                if step is None:
                    continue
                accepted_here += 1
                if bar is not None:
                    bar.update(step)
                if checkpoint is not None and accepted_here % checkpoint_every == 0:
                    st.save(checkpoint)
    finally:
        if bar is not None:
            bar.close()
    if checkpoint is not None:
        st.save(checkpoint)
    records = {k: np.array(v, float) for k, v in st.records.items()}
    meta = dict(checkpoint=checkpoint)
    if stalled_at is not None:
        meta.update(stalled_at=stalled_at, stall_from=float(mark_gamma))
    if stopped_at_event is not None:
        meta.update(stopped_at_event=stopped_at_event)
    return AQSResult(records, st.events, st.packing, config, finished, st.trials, meta=meta)
