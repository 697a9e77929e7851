"""Estimators behind the verdicts: numbers that measure a claim, not where fixed bins fall.

* :func:`dos_peak` — position of the maximum of D(omega) (Eq. 3.25) from a Gaussian kernel
  density on ln omega with a stated bandwidth ``h``.  With f(u) the density of u = ln omega,
  D(omega) = f(ln omega) / omega (times the fraction of modes), so the peak of D maximises
  f(u) e^{-u}; this is the quantity the thesis's D(omega) plots show, without the factor-2 bins
  of Sec. 3.4.1.
* :func:`band_median` — median frequency of a band of modes (e.g. psi^R > 1/2 below 10 omega_R).
* :func:`zero_crossing` — the first - to + sign change of y(x), linear in log x between the
  bracketing points (one sample path at a time, so that its spread is a sample-to-sample error).
* :func:`mean_se` — mean, sample standard deviation and standard error over independent samples.
"""
from __future__ import annotations

import numpy as np

#: default kernel bandwidth on ln omega: 0.1 (10 % in omega), a seventh of the thesis's bin
#: width ln 2 = 0.69, wide enough that N = 128 samples (~100 rotational modes) give a smooth peak
KDE_BANDWIDTH = 0.1


def _finite_positive(omega, name="omega") -> np.ndarray:
    w = np.asarray(omega, dtype=float).ravel()
    w = w[np.isfinite(w)]
    if w.size == 0:
        raise ValueError(f"{name} must hold at least one finite value")
    if np.any(w <= 0):
        raise ValueError(f"{name} must be > 0 (frequencies [1/t0])")
    return w


def log_kde(omega, u, h: float = KDE_BANDWIDTH) -> np.ndarray:
    """Gaussian kernel density of ln omega evaluated at ``u`` (= ln omega grid) [per unit ln omega].

    Parameters
    ----------
    omega : array
        Frequencies > 0 [1/t0].
    u : array
        Points u = ln(omega t0) at which to evaluate [dimensionless].
    h : float
        Kernel standard deviation on ln omega [dimensionless] (> 0).

    Returns
    -------
    ndarray
        f(u), same shape as ``u`` [per unit ln omega]; it integrates to 1 over u.
    """
    if not (np.isfinite(h) and h > 0):
        raise ValueError(f"h must be finite and > 0, got {h}")
    x = np.log(_finite_positive(omega))
    u = np.asarray(u, dtype=float)
    z = (u[:, None] - x[None, :]) / h
    return np.exp(-0.5 * z * z).sum(axis=1) / (x.size * h * np.sqrt(2 * np.pi))


def dos_peak(omega, h: float = KDE_BANDWIDTH, *, lo: float | None = None, hi: float | None = None,
             points: int = 2001) -> float:
    """Frequency [1/t0] of the maximum of D(omega) = f(ln omega) / omega on [lo, hi].

    ``f`` is :func:`log_kde` with bandwidth ``h``; the maximum is searched on a grid of
    ``points`` values of ln omega (spacing (ln hi - ln lo) / (points - 1), far below ``h``) and
    refined by a parabola through the three points around it.  Default window: the range of
    ``omega`` widened by 3 h.

    Parameters
    ----------
    omega : array
        Frequencies > 0 [1/t0].
    h : float
        Kernel standard deviation on ln omega [dimensionless].
    lo, hi : float, optional
        Search window [1/t0].
    points : int
        Grid points in ln omega.

    Returns
    -------
    float
        Peak frequency [1/t0].
    """
    w = _finite_positive(omega)
    a = np.log(lo) if lo is not None else np.log(w.min()) - 3 * h
    b = np.log(hi) if hi is not None else np.log(w.max()) + 3 * h
    if not b > a:
        raise ValueError(f"need lo < hi, got {lo}, {hi}")
    u = np.linspace(a, b, int(points))
    y = np.log(np.maximum(log_kde(w, u, h), 1e-300)) - u     # ln D up to a constant
    k = int(np.argmax(y))
    if 0 < k < u.size - 1:
        y0, y1, y2 = y[k - 1], y[k], y[k + 1]
        den = y0 - 2 * y1 + y2
        du = 0.5 * (y0 - y2) / den * (u[1] - u[0]) if den < 0 else 0.0
        return float(np.exp(u[k] + du))
    return float(np.exp(u[k]))


def band_median(omega) -> float:
    """Median frequency of a band of modes [1/t0].

    Parameters
    ----------
    omega : array
        Frequencies of the band [1/t0].

    Returns
    -------
    float
        Median [1/t0].
    """
    return float(np.median(_finite_positive(omega)))


def zero_crossing(x, y, *, log_x: bool = True) -> float:
    """First sign change of ``y`` from < 0 to >= 0 along increasing ``x``, interpolated linearly
    (in ln x with ``log_x``); NaN if ``y`` never changes sign that way.

    Parameters
    ----------
    x : array
        Increasing abscissa (e.g. frequency [1/t0]); > 0 with ``log_x``.
    y : array
        Ordinate, same length (any units).
    log_x : bool
        Interpolate in ln x.

    Returns
    -------
    float
        The crossing abscissa [units of x], or NaN.

    Raises
    ------
    ValueError
        If x and y differ in length, hold fewer than 2 points, x is not increasing, or x <= 0
        with ``log_x``.
    """
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if x.shape != y.shape or x.ndim != 1 or x.size < 2:
        raise ValueError("x and y must be 1-D of equal length >= 2")
    if np.any(np.diff(x) <= 0):
        raise ValueError("x must be increasing")
    if log_x and np.any(x <= 0):
        raise ValueError("x must be > 0 with log_x")
    t = np.log(x) if log_x else x
    idx = np.flatnonzero((y[:-1] < 0) & (y[1:] >= 0))
    if idx.size == 0:
        return float("nan")
    i = int(idx[0])
    ti = t[i] + (t[i + 1] - t[i]) * (-y[i]) / (y[i + 1] - y[i])
    return float(np.exp(ti) if log_x else ti)


def mean_se(values) -> tuple[float, float, float, int]:
    """(mean, sample standard deviation, standard error, n) over independent samples (NaN
    dropped); sd and se are NaN for n < 2.

    Parameters
    ----------
    values : array_like
        One value per independent sample (any units).

    Returns
    -------
    mean, sd, se : float
        In the units of ``values``.
    n : int
        Number of finite values.
    """
    v = np.asarray(values, dtype=float).ravel()
    v = v[np.isfinite(v)]
    n = int(v.size)
    if n == 0:
        return float("nan"), float("nan"), float("nan"), 0
    if n == 1:
        return float(v[0]), float("nan"), float("nan"), 1
    sd = float(v.std(ddof=1))
    return float(v.mean()), sd, sd / np.sqrt(n), n


__all__ = ["KDE_BANDWIDTH", "log_kde", "dos_peak", "band_median", "zero_crossing", "mean_se"]
