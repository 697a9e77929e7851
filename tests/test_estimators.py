"""thesis_repro.studies.estimators against distributions whose answer is known in closed form."""
import numpy as np
import pytest

from thesis_repro.studies import estimators as es


def test_dos_peak_of_lognormal():
    """omega = exp(u), u ~ N(mu, s^2): the kernel density smooths u to N(mu, s^2 + h^2), so
    D(omega) = f(ln omega)/omega peaks at exp(mu - s^2 - h^2).  Tolerance 0.05 in ln omega: the
    mode of a kernel estimate from n = 2e4 points scatters by ~ sigma n^{-1/5} ~ 0.03 (sigma =
    (s^2 + h^2)^{1/2} = 0.32); measured offsets over seeds 0-4 are 0.001-0.016."""
    rng = np.random.default_rng(0)
    mu, s, h = np.log(1e-4), 0.3, 0.1
    om = np.exp(rng.normal(mu, s, 20000))
    pk = es.dos_peak(om, h)
    assert abs(np.log(pk) - (mu - s * s - h * h)) < 0.05
    # independent of where any bin would fall: shifting all frequencies shifts the peak
    assert np.isclose(es.dos_peak(om * 3.0, h), 3.0 * pk, rtol=1e-3)


def test_dos_peak_single_mode_and_window():
    """One mode: D ∝ exp(-(u - u0)^2 / 2h^2 - u) peaks at u0 - h^2 exactly (up to the grid and
    parabola refinement, ~1e-6 in ln omega)."""
    assert np.isclose(np.log(es.dos_peak([2.0], 0.2)), np.log(2.0) - 0.04, atol=1e-5)
    with pytest.raises(ValueError, match="omega must be > 0"):
        es.dos_peak([0.0, 1.0])
    with pytest.raises(ValueError, match="h must be"):
        es.log_kde([1.0], [0.0], h=0.0)


def test_zero_crossing_exact_for_log_linear():
    """y = ln(x / 2.3) is linear in ln x: the interpolated crossing is 2.3 to round-off."""
    x = np.array([1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0])
    assert np.isclose(es.zero_crossing(x, np.log(x / 2.3)), 2.3, rtol=1e-12)
    assert np.isnan(es.zero_crossing(x, np.ones_like(x)))
    with pytest.raises(ValueError, match="increasing"):
        es.zero_crossing(x[::-1], x)


def test_mean_se():
    m, sd, se, n = es.mean_se([1.0, 2.0, 3.0, np.nan])
    assert (m, n) == (2.0, 3) and np.isclose(sd, 1.0) and np.isclose(se, 1 / np.sqrt(3))
    assert np.isnan(es.mean_se([4.0])[2])
