"""Error measures of the velocity-Verlet scheme of Eqs. (2.42)–(2.44) against a reference system.

Definitions (all errors are max-norms over components; q in [d], q-dot in [d/t0], xi_T in [d]):

* **local (one-step) error** (:func:`local_errors`): one step of length dt started from the exact
  state at t = 0, compared with the exact state at t = dt.  The scheme's force at the start of a
  step is f(q(t), Q(t - dt)) (Eq. 2.33), which needs the previous step.  Two conventions are
  measured (:func:`first_step_acceleration`):

  - ``"fresh"``: the force at t is f(q(t), q-dot(t)) — what :func:`thesis_repro.velocity_verlet`
    does at its first step;
  - ``"scheme"``: the force at t is f(q(t), Q(t - dt)) with
    Q(t - dt) = q-dot(t - dt) + dt f(q(t - dt), q-dot(t - dt)) / 2 built from the exact state at
    t - dt (Eqs. 2.33–2.35 truncated after one level; a deeper recursion changes Q(t - dt) by
    O(dt^2) only, i.e. the step by O(dt^3)).

  Leading terms (derived in the chapter): q: O(dt^3) in both conventions; q-dot:
  (dt^2/4) (df/dq-dot) f ("fresh") and (dt^2/2) (df/dq-dot) f ("scheme", the Eq. 2.38 term), so
  O(dt^2) with velocity-dependent forces and O(dt^3) without
  (:func:`predicted_qdot_coefficient`, :func:`measured_qdot_coefficient`).
* **global error** (:func:`global_errors`): the scheme run from the exact state at t = 0 to a
  fixed final time T = nsteps dt (kernel's own start, i.e. the "fresh" force at the first step),
  compared with the exact state at T.

A system is an :class:`~thesis_repro.studies.verlet_reference.Oscillator` or a
:class:`~thesis_repro.studies.verlet_reference.TwoDiskContact` (anything with ``initial()``,
``reference(t)``, ``acceleration(state, v=None)`` and ``integrate(state, dt, nsteps, acc0=None)``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from thesis_repro.studies.scales import log_grid
from thesis_repro.studies.verlet_orders import OrderFit, fit_order
from thesis_repro.studies.verlet_reference import State

__all__ = ["CONVENTIONS", "LOCAL_FLOOR", "GLOBAL_FLOOR", "state_errors", "ErrorCurve",
           "first_step_acceleration", "local_errors", "step_counts", "global_errors",
           "predicted_qdot_coefficient", "measured_qdot_coefficient"]

#: first-step force conventions of the local error (module docstring)
CONVENTIONS = ("fresh", "scheme")

LOCAL_FLOOR = 1e-13
"""Local errors below this are not fitted: ~1000 eps |q| with |q| <~ 0.5 d, where round-off of
the step and the reference's accuracy (DOP853 at rtol = atol = 1e-13 over one step) take over."""
GLOBAL_FLOOR = 1e-11
"""Global errors below this are not fitted: the reference over T = 1 is accurate to ~1e-12."""


def state_errors(a: State, b: State) -> tuple[float, float, float]:
    """Max-norm differences of two states.

    Parameters
    ----------
    a, b : State
        States of the same system.

    Returns
    -------
    e_q : float
        max |q_a - q_b| [d].
    e_qdot : float
        max |qdot_a - qdot_b| [d/t0].
    e_xi : float
        max |xi_a - xi_b| [d]; NaN when the system has no history.
    """
    eq = float(np.max(np.abs(a.q - b.q)))
    ev = float(np.max(np.abs(a.qdot - b.qdot)))
    ex = float(np.max(np.abs(a.xi - b.xi))) if a.xi.size else math.nan
    return eq, ev, ex


@dataclass
class ErrorCurve:
    """Errors of q, q-dot and xi_T versus dt.

    Attributes
    ----------
    kind : str
        ``"local"`` or ``"global"``.
    dt : ndarray
        Time steps [t0].
    q, qdot, xi : ndarray
        Max-norm errors [d], [d/t0], [d] (xi all NaN without history).
    convention : str
        Force used at the first step (``"fresh"`` or ``"scheme"``, see module docstring).
    t_final : float
        Final time T [t0] for global errors (NaN for local).
    """

    kind: str
    dt: np.ndarray
    q: np.ndarray
    qdot: np.ndarray
    xi: np.ndarray
    convention: str = "fresh"
    t_final: float = math.nan

    def fit(self, variable: str, **kw) -> "OrderFit":
        """:func:`fit_order` of ``variable`` in {"q", "qdot", "xi"} (keywords passed on).

        Parameters
        ----------
        variable : {"q", "qdot", "xi"}
            State component.
        **kw
            ``floor``, ``dt_max`` of :func:`fit_order`.

        Returns
        -------
        OrderFit
        """
        if variable not in ("q", "qdot", "xi"):
            raise ValueError(f"variable must be 'q', 'qdot' or 'xi', got {variable!r}")
        return fit_order(self.dt, getattr(self, variable), **kw)


def _check_dts(dts, name="dts"):
    dts = np.atleast_1d(np.asarray(dts, dtype=float))
    if dts.ndim != 1 or dts.size == 0 or not np.all(np.isfinite(dts)) or np.any(dts <= 0):
        raise ValueError(f"{name} must be a non-empty 1-D array of finite values > 0")
    return dts


def _check_convention(convention):
    if convention not in CONVENTIONS:
        raise ValueError(f"convention must be one of {CONVENTIONS}, got {convention!r}")
    return convention


def first_step_acceleration(system, dt: float, convention: str):
    """Acceleration used by the first step from the exact state at t = 0.

    ``"fresh"``: None (the integrator evaluates f(q(0), q-dot(0)) itself).
    ``"scheme"``: f(q(0), Q(-dt)), Q(-dt) = q-dot(-dt) + dt f(q(-dt), q-dot(-dt)) / 2 with the
    exact state at -dt (Eqs. 2.33–2.35, recursion truncated after one level).

    Parameters
    ----------
    system : Oscillator or TwoDiskContact
    dt : float
        Time step [t0].
    convention : {"fresh", "scheme"}

    Returns
    -------
    None or ndarray
        The acceleration [d/t0^2], shaped like the system's q.
    """
    _check_convention(convention)
    if convention == "fresh":
        return None
    sm = system.reference(-dt)
    Qm = sm.qdot + 0.5 * dt * system.acceleration(sm)
    return system.acceleration(system.initial(), v=Qm)


def local_errors(system, dts, *, convention: str = "fresh") -> ErrorCurve:
    """One-step errors of q, q-dot, xi_T from the exact state at t = 0 (module docstring).

    Parameters
    ----------
    system : Oscillator or TwoDiskContact
    dts : array_like
        Time steps [t0], > 0.
    convention : {"fresh", "scheme"}
        Force used at the step's start.

    Returns
    -------
    ErrorCurve (kind "local").
    """
    dts = _check_dts(dts)
    _check_convention(convention)
    s0 = system.initial()
    out = np.empty((dts.size, 3))
    for k, dt in enumerate(dts):
        acc0 = first_step_acceleration(system, dt, convention)
        num = system.integrate(s0, dt, 1, acc0=acc0)
        out[k] = state_errors(num, system.reference(dt))
    return ErrorCurve("local", dts, out[:, 0], out[:, 1], out[:, 2], convention)


def step_counts(t_final: float, dt_max: float = 0.1, dt_min: float = 3e-4, n: int = 11):
    """Integer step counts giving about ``n`` log-spaced dt = t_final / nsteps in [dt_min, dt_max].

    Parameters
    ----------
    t_final : float
        Final time T [t0], > 0.
    dt_max, dt_min : float
        Range of the time steps [t0], 0 < dt_min < dt_max.
    n : int
        Number of log-spaced steps before rounding (duplicates are removed).

    Returns
    -------
    ndarray of int, increasing, >= 1.
    """
    if not (t_final > 0 and 0 < dt_min < dt_max):
        raise ValueError("need t_final > 0 and 0 < dt_min < dt_max")
    if int(n) < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    counts = np.unique(np.round(log_grid(t_final / dt_max, t_final / dt_min, n)).astype(int))
    return counts[counts >= 1]


def global_errors(system, t_final: float = 1.0, nsteps=None) -> ErrorCurve:
    """Errors at the fixed final time T = nsteps dt, from the exact state at t = 0.

    Parameters
    ----------
    system : Oscillator or TwoDiskContact
    t_final : float
        T [t0], > 0.
    nsteps : array_like of int, optional
        Step counts (default :func:`step_counts` of T: dt from 0.1 to 3e-4).

    Returns
    -------
    ErrorCurve (kind "global", convention "fresh": the integrator's own start).
    """
    if not (math.isfinite(t_final) and t_final > 0):
        raise ValueError(f"t_final must be finite and > 0, got {t_final}")
    counts = step_counts(t_final) if nsteps is None else np.asarray(nsteps, dtype=int)
    if counts.ndim != 1 or counts.size == 0 or np.any(counts < 1):
        raise ValueError("nsteps must be a non-empty 1-D array of integers >= 1")
    ref = system.reference(t_final)
    s0 = system.initial()
    dts = t_final / counts
    out = np.empty((counts.size, 3))
    for k, (n, dt) in enumerate(zip(counts, dts)):
        out[k] = state_errors(system.integrate(s0, dt, int(n)), ref)
    return ErrorCurve("global", dts, out[:, 0], out[:, 1], out[:, 2], "fresh", float(t_final))


def predicted_qdot_coefficient(system, convention: str = "fresh", h: float = 1e-6) -> float:
    """Leading coefficient C of the local q-dot error |e| ~ C dt^2 predicted by the derivation.

    e = -(c dt^2) (d f~/d q-dot) f~ + O(dt^3) at the start state, with c = 1/4 for the "fresh"
    first-step force and c = 1/2 for the scheme's own force (the Eq. 2.38 term), f~ the
    generalized acceleration.  The directional derivative is taken by central differences of the
    system's acceleration (the force kernel for :class:`TwoDiskContact`) with step ``h`` [t0].

    Parameters
    ----------
    system : Oscillator or TwoDiskContact
        The test system.
    convention : {"fresh", "scheme"}
        First-step force convention (c = 1/4 or 1/2).
    h : float
        Central-difference step [t0]: q-dot is varied by +-h f~.

    Returns
    -------
    float
        max-norm of c (d f~/d q-dot) f~ [d / t0^3]; 0 for velocity-independent forces.
    """
    _check_convention(convention)
    c = 0.25 if convention == "fresh" else 0.5
    s = system.initial()
    a = system.acceleration(s)
    jp = system.acceleration(s, v=s.qdot + h * a)
    jm = system.acceleration(s, v=s.qdot - h * a)
    return float(np.max(np.abs(c * (jp - jm) / (2 * h))))


def measured_qdot_coefficient(curve: ErrorCurve, floor: float = LOCAL_FLOOR) -> float:
    """err_qdot / dt^2 [d/t0^3] at the smallest dt of a local curve whose error exceeds ``floor``.

    The measured counterpart of :func:`predicted_qdot_coefficient`.

    Parameters
    ----------
    curve : ErrorCurve
        A local error curve.
    floor : float
        Error floor [d/t0] below which points are round-off.

    Returns
    -------
    float
        err_qdot / dt^2 [d/t0^3].

    Raises
    ------
    ValueError
        If no q-dot error of the curve exceeds ``floor`` [d/t0].
    """
    ok = np.flatnonzero(curve.qdot > floor)
    if ok.size == 0:
        raise ValueError("no local q-dot error above the floor")
    k = ok[np.argmin(curve.dt[ok])]
    return float(curve.qdot[k] / curve.dt[k] ** 2)
