"""Accuracy of the velocity-Verlet scheme of Eqs. (2.42)–(2.44) versus the time step (Sec. 2.4.1).

The thesis (Sec. 2.4.1) argues from Taylor expansions that the scheme is "second-order for q and
first-order for q-dot" when the force depends on the velocity.  Chapter 2 *measures* what the
scheme does; this module is its study: :func:`measure` (local and global errors of one system with
fitted and derived orders, a :class:`Measurement`), the dt grids per scale (:func:`scale_grids`)
and :func:`run_chapter2` (every system of the chapter).  The parts live in

============================================  ======================================================
:mod:`thesis_repro.studies.verlet_reference`  the reference systems (:class:`Oscillator` with its
                                              exact solution, :class:`TwoDiskContact` with its own
                                              ODE force law and a solve_ivp reference),
                                              :func:`verlet_1dof`, :func:`kernel_step`,
                                              :func:`standard_systems`
:mod:`thesis_repro.studies.verlet_errors`     local / global error definitions
                                              (:func:`local_errors`, :func:`global_errors`,
                                              :class:`ErrorCurve`), the fit floors and the q-dot
                                              error coefficients
:mod:`thesis_repro.studies.verlet_orders`     least-squares orders (:func:`fit_order`,
                                              :class:`OrderFit`), the derived orders
                                              (:func:`derived_orders`) and :func:`order_tolerance`
============================================  ======================================================

and every name of them is importable from here
(``from thesis_repro.studies import verlet_accuracy as va``; ``va.Oscillator``,
``va.fit_order``, ...).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from thesis_repro.studies.verlet_errors import (
    CONVENTIONS, GLOBAL_FLOOR, LOCAL_FLOOR, ErrorCurve, _check_dts, first_step_acceleration,
    global_errors, local_errors, measured_qdot_coefficient, predicted_qdot_coefficient,
    state_errors, step_counts)
from thesis_repro.studies.scales import log_grid
from thesis_repro.studies.verlet_orders import (
    ORDER_ALLOWANCE, OrderFit, derived_orders, expected_orders, fit_order, order_tolerance)
from thesis_repro.studies.verlet_reference import (
    REF_ATOL, REF_RTOL, Oscillator, State, TwoDiskContact, central_impact_system,
    default_two_disk_state, kernel_step, standard_systems, verlet_1dof)

__all__ = [
    # the study (this module)
    "ASYMPTOTIC", "Measurement", "measure", "scale_grids", "run_chapter2",
    # verlet_reference
    "REF_RTOL", "REF_ATOL", "State", "Oscillator", "verlet_1dof", "default_two_disk_state",
    "TwoDiskContact", "kernel_step", "central_impact_system", "standard_systems",
    # verlet_errors
    "CONVENTIONS", "LOCAL_FLOOR", "GLOBAL_FLOOR", "state_errors", "ErrorCurve",
    "first_step_acceleration", "local_errors", "step_counts", "global_errors",
    "predicted_qdot_coefficient", "measured_qdot_coefficient",
    # verlet_orders
    "OrderFit", "fit_order", "derived_orders", "expected_orders", "ORDER_ALLOWANCE",
    "order_tolerance",
]


ASYMPTOTIC = 0.1
"""Fits use dt <= ASYMPTOTIC / rate, rate = :meth:`fastest_rate` of the system (dt rate <= 0.1)."""


@dataclass
class Measurement:
    """Local and global errors of one system with fitted and derived orders.

    Attributes
    ----------
    name : str
    rate : float
        Fastest rate of the linearised flow [1/t0]; fits use dt <= ``dt_fit_max``.
    dt_fit_max : float
        ASYMPTOTIC / rate [t0].
    local : dict of str -> ErrorCurve
        One curve per first-step convention ("fresh", "scheme").
    glob : ErrorCurve
        Errors at t_final.
    fits : dict
        ``fits[(kind, variable, convention)] -> OrderFit`` with kind in {"local", "global"}
        (global curves have convention "fresh"); absent where not applicable.
    expected : dict
        :func:`derived_orders`.
    qdot_ratio : float
        local q-dot error "scheme" / "fresh" at the smallest dt above the floor; the derivation
        predicts 2 for velocity-dependent forces (leading terms (dt^2/2) f df/dqdot versus
        (dt^2/4) f df/dqdot) and 1 otherwise (the conventions coincide).
    velocity_dependent, has_history : bool
    """

    name: str
    rate: float
    dt_fit_max: float
    local: dict
    glob: ErrorCurve
    fits: dict
    expected: dict
    qdot_ratio: float
    velocity_dependent: bool
    has_history: bool

    def order(self, kind: str, variable: str, convention: str = "fresh") -> OrderFit:
        """The fit of ``variable`` for ``kind`` ("local"/"global") and ``convention``.

        Parameters
        ----------
        kind : {"local", "global"}
            One-step or fixed-time error.
        variable : {"q", "qdot", "xi"}
            State component.
        convention : {"fresh", "scheme"}
            First-step force of the local errors (global errors use "fresh").

        Returns
        -------
        OrderFit

        Raises
        ------
        KeyError
            If that fit was not measured.
        """
        key = (kind, variable, "fresh" if kind == "global" else convention)
        if key not in self.fits:
            raise KeyError(f"no fit for {key} in {self.name}")
        return self.fits[key]

    def rows(self):
        """Table rows (system, kind, convention, variable, slope, stderr, n, dt range, derived).

        Returns
        -------
        list of dict
            One per fit; dt range [t0].
        """
        out = []
        for (kind, var, conv), f in self.fits.items():
            out.append({"system": self.name, "kind": kind, "convention": conv, "variable": var,
                        "order": f.slope, "stderr": f.stderr, "curvature": f.curvature,
                        "points": f.n, "dt_min": f.dt_min, "dt_max": f.dt_max,
                        "derived": self.expected[f"{kind}_{var}"]})
        return out


def measure(system, *, local_dts=None, t_final: float = 1.0, nsteps=None,
            conventions=CONVENTIONS) -> Measurement:
    """Local errors (both conventions), global errors at ``t_final``, and their fitted orders.

    Parameters
    ----------
    system : Oscillator or TwoDiskContact
    local_dts : array_like, optional
        Steps for the local errors [t0] (default 16 log-spaced from 0.1 to 1e-5).
    t_final : float
        T for the global errors [t0].
    nsteps : array_like of int, optional
        Step counts for the global errors (default dt = T/nsteps from 0.1 to 1e-4, 10 points).
    conventions : sequence of str
        First-step conventions for the local errors.

    Returns
    -------
    Measurement
        Fits use dt <= ASYMPTOTIC / rate and errors above LOCAL_FLOOR / GLOBAL_FLOOR.
    """
    local_dts = log_grid(0.1, 1e-5, 16) if local_dts is None else _check_dts(local_dts)
    if nsteps is None:
        nsteps = step_counts(t_final, 0.1, 1e-4, 10)
    rate = system.fastest_rate()
    dtm = ASYMPTOTIC / rate
    local = {c: local_errors(system, local_dts, convention=c) for c in conventions}
    glob = global_errors(system, t_final, nsteps)
    variables = ("q", "qdot", "xi") if system.has_history else ("q", "qdot")
    fits = {}
    for c, curve in local.items():
        for v in variables:
            fits[("local", v, c)] = curve.fit(v, floor=LOCAL_FLOOR, dt_max=dtm)
    for v in variables:
        fits[("global", v, "fresh")] = glob.fit(v, floor=GLOBAL_FLOOR, dt_max=dtm)
    ratio = math.nan
    if "fresh" in local and "scheme" in local:
        f, s = local["fresh"], local["scheme"]
        ok = np.flatnonzero((f.qdot > LOCAL_FLOOR) & (s.qdot > LOCAL_FLOOR))
        if ok.size:
            k = ok[np.argmin(f.dt[ok])]
            ratio = float(s.qdot[k] / f.qdot[k])
    return Measurement(getattr(system, "name", type(system).__name__), rate, dtm, local, glob,
                       fits, expected_orders(system), ratio, bool(system.velocity_dependent),
                       bool(system.has_history))


def scale_grids(scale: str) -> dict:
    """dt grids of Chapter 2 per scale ('quick': 16 local / 10 global points, no variants;
    'paper': 31 / 19 points and the variant systems).

    Parameters
    ----------
    scale : {"quick", "paper"}
        Scale of the run.

    Returns
    -------
    dict
        ``local_dts`` (steps of the local errors, 0.1 to 1e-5 [t0]), ``nsteps`` (step counts of
        the global errors, dt = T / nsteps from 0.1 to 1e-4 [t0]), ``t_final`` (T = 1 [t0]),
        ``variants`` (bool, passed to :func:`standard_systems`).

    Raises
    ------
    ValueError
        If ``scale`` is not 'quick' or 'paper'.
    """
    if scale not in ("quick", "paper"):
        raise ValueError(f"scale must be 'quick' or 'paper', got {scale!r}")
    if scale == "quick":
        return {"local_dts": log_grid(0.1, 1e-5, 16),
                "nsteps": step_counts(1.0, 0.1, 1e-4, 10), "t_final": 1.0, "variants": False}
    return {"local_dts": log_grid(0.1, 1e-5, 31),
            "nsteps": step_counts(1.0, 0.1, 1e-4, 19), "t_final": 1.0, "variants": True}


def run_chapter2(scale: str = "quick") -> dict:
    """:func:`measure` for every system of :func:`standard_systems` on the grids of the scale.

    Parameters
    ----------
    scale : {"quick", "paper"}
        Grid sizes (:func:`scale_grids`).

    Returns
    -------
    dict name -> Measurement
    """
    g = scale_grids(scale)
    systems = standard_systems(include_variants=g["variants"])
    return {name: measure(s, local_dts=g["local_dts"], t_final=g["t_final"], nsteps=g["nsteps"])
            for name, s in systems.items()}


# ---------------------------------------------------------------------------------------------
# Chapter 2 as study calls (chapters/ch2_verlet_accuracy.py)

def chapter2_results(scale: str = "quick") -> dict:
    """:func:`run_chapter2` at ``scale`` as one record of the store.

    Unit ``ch2_verlet``, keyed by the scale and its grids.

    Parameters
    ----------
    scale : {"quick", "paper"}
        Grid sizes (:func:`scale_grids`).

    Returns
    -------
    dict
        ``{system name: Measurement}``.
    """
    from thesis_repro.store.cached import cached
    grids = scale_grids(scale)
    grid_params = {k: v.tolist() if isinstance(v, np.ndarray) else v for k, v in grids.items()}
    return cached("ch2_verlet", {"scale": scale, "grids": grid_params}, run_chapter2, scale)


def central_impact_control(scale: str = "quick"):
    """The history-update control of Chapter 2.

    Local errors of a central impact with spins only (dn/dt(0) = 0,
    :func:`central_impact_system` with the Hertz model and k_T = k_N), one record of the store
    (unit ``ch2_central_impact``).

    Parameters
    ----------
    scale : {"quick", "paper"}
        Grid sizes (:func:`scale_grids`: its local dt grid).

    Returns
    -------
    errors : ErrorCurve
        The local errors versus dt [t0].
    fit : OrderFit
        The fitted order of the local error of xi_T (asymptotic range, above the fit floor).
    """
    from thesis_repro.store.cached import cached
    from thesis_repro.kernel.model import ContactModel
    grids = scale_grids(scale)
    control = central_impact_system(ContactModel(normal="hertz", kt=1.0))  # = hertz_tangential
    ctrl = cached("ch2_central_impact", {"scale": scale, "dts": grids["local_dts"].tolist()},
                  local_errors, control, grids["local_dts"])
    return ctrl, ctrl.fit("xi", floor=LOCAL_FLOOR, dt_max=ASYMPTOTIC / control.fastest_rate())


def figure_columns(results: dict) -> dict:
    """CSV columns of Fig. 2.1.

    Parameters
    ----------
    results : dict
        ``{system name: Measurement}`` (:func:`chapter2_results`).

    Returns
    -------
    dict
        Every local curve (both first-step conventions) and every global curve: dt [t0] and the
        errors of q, q-dot and xi_T per system, ``{column name: array}``.
    """
    columns = {}
    for name, m in results.items():
        for conv, curve in m.local.items():
            columns[f"local_dt_{name}_{conv}"] = curve.dt
            for var in ("q", "qdot", "xi"):
                columns[f"local_{var}_{name}_{conv}"] = getattr(curve, var)
        columns[f"global_dt_{name}"] = m.glob.dt
        for var in ("q", "qdot", "xi"):
            columns[f"global_{var}_{name}"] = getattr(m.glob, var)
    return columns


def fitted_orders(results: dict) -> dict:
    """The fitted orders rounded to 4 digits (Fig. 2.1 metadata).

    Parameters
    ----------
    results : dict
        ``{system name: Measurement}``.

    Returns
    -------
    dict
        ``{kind_var_conv_system: [slope, stderr]}``.
    """
    return {f"{kind}_{var}_{conv}_{name}": [round(f.slope, 4), round(f.stderr, 4)]
            for name, m in results.items() for (kind, var, conv), f in m.fits.items()}


def order_disagreements(results: dict) -> list[str]:
    """Every fitted order outside its derived value +- :func:`order_tolerance`, as text.

    Parameters
    ----------
    results : dict
        ``{system name: Measurement}``.

    Returns
    -------
    list of str
        One line per disagreement (empty when all agree).
    """
    bad = []
    for name, m in results.items():
        for (kind, var, conv), f in m.fits.items():
            exp = m.expected[f"{kind}_{var}"]
            tol = order_tolerance(f)
            if not abs(f.slope - exp) <= tol:
                bad.append(f"{name} {kind} {var} ({conv}): {f.slope:.3f} vs derived {exp:g} "
                           f"± {tol:.3f}")
    return bad


def order_groups(results: dict) -> dict:
    """The systems grouped as Chapter 2 discusses them.

    Parameters
    ----------
    results : dict
        ``{system name: Measurement}``.

    Returns
    -------
    dict
        ``velocity`` (velocity-dependent forces), ``conservative`` (no history) and ``history``
        (elastic tangential spring): lists of Measurement.
    """
    return {"velocity": [m for m in results.values() if m.velocity_dependent],
            "conservative": [m for m in results.values()
                             if not m.velocity_dependent and not m.has_history],
            "history": [m for m in results.values()
                        if not m.velocity_dependent and m.has_history]}


def order_span(ms, kind: str, var: str) -> str:
    """'min…max' of the fitted orders of (kind, var) over systems ``ms``.

    Parameters
    ----------
    ms : list of Measurement
        The systems.
    kind : str
        ``"local"`` or ``"global"``.
    var : str
        ``"q"``, ``"qdot"`` or ``"xi"``.

    Returns
    -------
    str
        The span of the fresh-convention slopes ('—' if none).
    """
    s = [m.fits[(kind, var, "fresh")].slope for m in ms if (kind, var, "fresh") in m.fits]
    return f"{min(s):.3f}…{max(s):.3f}" if s else "—"


def orders_agree(ms, kind: str, var: str) -> bool:
    """Whether all fits of (kind, var) of these systems agree with their derived order.

    Parameters
    ----------
    ms : list of Measurement
        The systems.
    kind : str
        ``"local"`` or ``"global"``.
    var : str
        ``"q"``, ``"qdot"`` or ``"xi"``.

    Returns
    -------
    bool
        True if every fit (both first-step conventions) is within :func:`order_tolerance`.
    """
    return all(abs(m.fits[(kind, var, c)].slope - m.expected[f"{kind}_{var}"])
               <= order_tolerance(m.fits[(kind, var, c)])
               for m in ms for c in ("fresh", "scheme") if (kind, var, c) in m.fits)
