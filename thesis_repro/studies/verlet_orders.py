"""Orders of the velocity-Verlet scheme (Eqs. 2.42–2.44): fitted, derived, and the tolerance
between them (Sec. 2.4.1).

* :func:`fit_order` fits log(err) = p log(dt) + c by least squares and returns p with its
  standard error and the slopes of the two halves of the window (:class:`OrderFit`).
* :func:`derived_orders` states the orders derived in Chapter 2 from the Taylor expansions of
  Eqs. (2.28)–(2.41), refined for velocity-dependent forces (the Eq. 2.38 term) and for a
  tangential history with a rotating normal; :func:`expected_orders` applies it to a system of
  :mod:`thesis_repro.studies.verlet_reference`.
* :func:`order_tolerance` is the tolerance on |fitted - derived| used by the validation.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from thesis_repro.studies.verlet_reference import TwoDiskContact

__all__ = ["OrderFit", "fit_order", "derived_orders", "expected_orders", "ORDER_ALLOWANCE",
           "order_tolerance"]


@dataclass(frozen=True)
class OrderFit:
    """Least-squares fit log(err) = slope log(dt) + intercept.

    Attributes
    ----------
    slope : float
        Fitted order p (err ~ C dt^p).
    stderr : float
        Standard error of the slope (from the residual variance, n - 2 degrees of freedom);
        NaN when only two points were used.
    intercept : float
        log(C).
    n : int
        Number of points used.
    dt_min, dt_max : float
        Range of dt used [t0].
    half_slopes : tuple of float
        Slopes fitted separately on the larger-dt and smaller-dt halves of the points used
        (their difference measures the pre-asymptotic curvature).
    """

    slope: float
    stderr: float
    intercept: float
    n: int
    dt_min: float
    dt_max: float
    half_slopes: tuple = (math.nan, math.nan)

    @property
    def prefactor(self) -> float:
        """C of err ~ C dt^slope."""
        return math.exp(self.intercept)

    @property
    def curvature(self) -> float:
        """|slope(large-dt half) - slope(small-dt half)| (NaN with fewer than 6 points)."""
        return abs(self.half_slopes[0] - self.half_slopes[1])


def _lsq(x, y):
    n = x.size
    xm, ym = x.mean(), y.mean()
    sxx = np.sum((x - xm) ** 2)
    slope = float(np.sum((x - xm) * (y - ym)) / sxx)
    icpt = float(ym - slope * xm)
    if n > 2:
        res = y - (icpt + slope * x)
        se = float(math.sqrt(np.sum(res ** 2) / (n - 2) / sxx))
    else:
        se = math.nan
    return slope, se, icpt


def fit_order(dt, err, *, floor: float = 1e-13, dt_max: float = math.inf) -> OrderFit:
    """Order p of err ~ C dt^p by least squares on log-log.

    Parameters
    ----------
    dt, err : array_like
        Time steps [t0] (> 0) and errors (same length) [units of the state component].
    floor : float
        Points with err < floor are excluded (round-off / reference-accuracy regime) [units of
        err].
    dt_max : float
        Points with dt > dt_max are excluded (pre-asymptotic regime) [t0].

    Returns
    -------
    OrderFit

    Raises
    ------
    ValueError
        If the arrays differ in length, dt is not positive, or fewer than 3 points remain.
    """
    dt = np.asarray(dt, dtype=float)
    err = np.asarray(err, dtype=float)
    if dt.shape != err.shape or dt.ndim != 1:
        raise ValueError(f"dt and err must be 1-D of equal length, got {dt.shape} and {err.shape}")
    if not np.all(np.isfinite(dt)) or np.any(dt <= 0):
        raise ValueError("dt must be finite and > 0")
    if not (floor >= 0):
        raise ValueError(f"floor must be >= 0, got {floor}")
    m = np.isfinite(err) & (err > floor) & (dt <= dt_max)
    if m.sum() < 3:
        raise ValueError(f"need at least 3 points with err > floor = {floor:g} and dt <= "
                         f"{dt_max:g}, got {int(m.sum())}")
    x = np.log(dt[m])
    y = np.log(err[m])
    o = np.argsort(x)
    x, y = x[o], y[o]
    slope, se, icpt = _lsq(x, y)
    half = (math.nan, math.nan)
    if x.size >= 6:
        h = x.size // 2
        half = (_lsq(x[-h:], y[-h:])[0], _lsq(x[:h], y[:h])[0])   # (large dt, small dt)
    return OrderFit(slope, se, icpt, int(x.size), float(np.exp(x[0])), float(np.exp(x[-1])),
                    half)


def derived_orders(velocity_dependent: bool, history: bool = False,
                   rotating_normal: bool = True) -> dict:
    """Orders p of err ~ dt^p derived in Chapter 2 for Eqs. (2.42)–(2.44).

    Parameters
    ----------
    velocity_dependent : bool
        Forces depend on q-dot (dashpots, drag).
    history : bool
        A tangential history xi_T is integrated (frictional contact).
    rotating_normal : bool
        The contact normal rotates (oblique motion), so the history increment dt Q projected
        with the new-position normal n(t + dt) misses the midpoint rule by O(dt^2).

    Returns
    -------
    dict with keys ``local_q``, ``local_qdot``, ``local_xi``, ``global_q``, ``global_qdot``,
    ``global_xi`` (NaN where not applicable).

    Notes
    -----
    Local: q is O(dt^3) always; q-dot is O(dt^2) with velocity-dependent forces (the force at
    t + dt uses Q(t) = q-dot(t + dt) - dt f / 2 + O(dt^2)) and O(dt^3) otherwise (trapezoidal
    rule).  xi_T: the increment dt Q projected on the tangent of n(t + dt) differs from the
    exact integral of v_T by O(dt^2) when n rotates (and the projection shortens a rotated xi_T
    by |xi_T| (1 - cos d theta) = O(dt^2)), so O(dt^2) locally.
    Global: a systematic local error O(dt^{k+1}) in any state component gives O(dt^k)
    globally (N = T/dt steps, errors propagated by a bounded flow), so 2 for a conservative
    force of q alone, 1 as soon as the forces depend on the velocity or on a history whose
    local error is O(dt^2).
    """
    nan = math.nan
    xi_local = (2.0 if rotating_normal else 3.0) if history else nan
    first = velocity_dependent or (history and rotating_normal)
    g = 1.0 if first else 2.0
    return {"local_q": 3.0, "local_qdot": 2.0 if velocity_dependent else 3.0,
            "local_xi": xi_local, "global_q": g, "global_qdot": g,
            "global_xi": g if history else nan}


def expected_orders(system) -> dict:
    """:func:`derived_orders` of a system of
    :func:`thesis_repro.studies.verlet_reference.standard_systems`.

    Every :class:`~thesis_repro.studies.verlet_reference.TwoDiskContact` is taken to have a rotating
    normal (``rotating_normal=True``).  For a
    :func:`~thesis_repro.studies.verlet_reference.central_impact_system` (dn/dt = 0 at t = 0) call
    ``derived_orders(..., rotating_normal=False)`` instead: local xi_T order 3.

    Parameters
    ----------
    system : Oscillator or TwoDiskContact
        A system of :func:`thesis_repro.studies.verlet_reference.standard_systems`.

    Returns
    -------
    dict
        As :func:`derived_orders`.
    """
    return derived_orders(system.velocity_dependent, system.has_history,
                          rotating_normal=isinstance(system, TwoDiskContact))


ORDER_ALLOWANCE = 0.05
"""Allowance added to a fitted order's tolerance for the next term of the error expansion that
the least-squares slope cannot resolve inside the window (dt rate <= 0.1 bends a log-log slope
by <~ 0.05 when the next coefficient is of the order of the leading one)."""


def order_tolerance(fit: OrderFit) -> float:
    """Tolerance on |fitted - derived order|: 3 stderr + pre-asymptotic curvature + allowance.

    The curvature (difference of the slopes of the two halves of the window, measured) is
    replaced by 0.2 when fewer than 6 points were fitted, and so is a NaN standard error (two
    points).

    Parameters
    ----------
    fit : OrderFit

    Returns
    -------
    float
        3 stderr + curvature + :data:`ORDER_ALLOWANCE` (dimensionless, in units of the order).
    """
    curv = fit.curvature if math.isfinite(fit.curvature) else 0.2
    se = fit.stderr if math.isfinite(fit.stderr) else 0.2
    return 3.0 * se + curv + ORDER_ALLOWANCE
