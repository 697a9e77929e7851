"""Unit tests of thesis_repro.precursor: the fits recover known exponents from synthetic data, and
bad input raises ValueError naming the argument."""
import numpy as np
import pytest

from thesis_repro import precursor as pc


def test_fit_power_exact():
    s = 10.0 ** -np.arange(4, 10, 0.5)
    f = pc.fit_power(s, 0.3 * s ** 0.5)
    # exact power law: slope and prefactor to round-off of log/lstsq (~1e-12)
    assert abs(f["beta"] - 0.5) < 1e-12 and abs(f["A"] - 0.3) < 1e-10


def test_fit_power_corrected_recovers_B():
    s = 10.0 ** -np.arange(6, 9.01, 0.25)
    lam = 0.15 * s ** 0.5 * np.exp(-120 * np.sqrt(s))
    f = pc.fit_power_corrected(s, lam)
    # the model log lam = log A + beta log s + B s^1/2 is exact here
    assert abs(f["beta"] - 0.5) < 1e-9 and abs(f["B"] + 120) < 1e-5


def test_fit_sqrt_law_gamma_c():
    g = 0.04 - 10.0 ** -np.arange(6, 9.01, 0.25)
    f = pc.fit_sqrt_law(g, np.sqrt(0.02 * (0.04 - g)))
    # lambda^2 linear in gamma: gamma_c and slope exact to round-off (~1e-15 relative to 0.04)
    assert abs(f["gamma_c"] - 0.04) < 1e-12 and abs(f["a"] - 0.02) < 1e-9


def test_bad_input():
    with pytest.raises(ValueError, match="at least 3"):
        pc.fit_power([1e-3, 1e-4], [1.0, 2.0])
    with pytest.raises(ValueError, match="dgamma"):
        pc.refine_event(None, None, -1.0, 1e-5)
    with pytest.raises(ValueError, match="sigma_drop"):
        pc.refine_event(None, None, 1e-3, 0.0)
    with pytest.raises(ValueError, match="dgamma_th"):
        pc.refine_event(None, None, 1e-3, 1e-5, dgamma_th=3e-9)
    with pytest.raises(ValueError, match="scale"):
        pc.study_specs("huge")


#: a tiny frictionless Hertz study: N = 16, seed 4, scan 1e-3 to 0.05 (a stress drop at
#: gamma ~ 0.0446), refined to 1e-5 (~3 s on 2 shared cores)
TINY = pc.StudySpec("hertz0", 16, 4, 1e-3, 0.05, 1e-5)


@pytest.fixture
def results(tmp_path, monkeypatch):
    monkeypatch.setenv("THESIS_REPRO_RESULTS", str(tmp_path))
    monkeypatch.delenv("THESIS_REPRO_NO_COMPUTE", raising=False)
    return tmp_path


def test_store_path_equals_file_cache_to_the_bit(results):
    from thesis_repro.store import Store
    old = pc._precursor_study_npz(TINY)
    st = Store(results)
    new = pc.precursor_study(TINY, store=st)
    again = pc.precursor_study(TINY, store=st)
    assert list(new) == list(old) == list(again)
    for k in old:                     # same computation, same order of operations: bit-equal
        assert new[k].dtype == old[k].dtype and np.array_equal(new[k], old[k]), k
        assert np.array_equal(again[k], old[k]), k
