"""Unit tests of thesis_repro.studies.appG_precursor: the fits recover known exponents from synthetic data, and
bad input raises ValueError naming the argument."""
import numpy as np
import pytest

from thesis_repro.studies import appG_precursor as pc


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


def test_one_record_computed_once_then_loaded(results, monkeypatch):
    import json
    from thesis_repro.store.records import Store
    st = Store(results)
    new = pc.precursor_study(TINY, store=st)
    monkeypatch.setenv("THESIS_REPRO_NO_COMPUTE", "1")       # the second call must not compute
    again = pc.precursor_study(TINY, store=st)
    assert (st.computed, st.loaded) == (1, 1)
    assert list(new) == list(again)
    for k in new:
        assert new[k].dtype == again[k].dtype and np.array_equal(new[k], again[k]), k
    sidecars = list((results / pc.PRECURSOR_UNIT).glob("*.json"))
    assert len(sidecars) == 1 and not (results / "ch4").exists()
    meta = json.loads(sidecars[0].read_text())
    assert meta["params"] == pc.precursor_params(TINY) and meta["seed"] == TINY.seed
    assert meta["git_commit"] and meta["versions"]["numpy"] and meta["npz_sha256"]
    assert meta["status"]["residual"] == max(new["path_residual"].max(), new["app_residual"].max())
    # decimal refinement brackets the event within Delta gamma_Th (rounding of the strain sums
    # ~1e-16), and the accepted plastic step drops by more than the threshold
    gm, gp = float(new["gamma_minus"]), float(new["gamma_plus"])
    assert 0 < gp - gm <= TINY.dgamma_th * (1 + 1e-9)
    assert float(new["sigma_minus"] - new["sigma_plus"]) > float(new["sigma_drop"])
    # approach states lie at gamma_c - s for the grid values above the refinement start
    assert np.all(np.isin(new["s"].round(15), pc.APPROACH_S.round(15)))


def test_force_recomputes_and_no_compute_refuses(results, monkeypatch):
    from thesis_repro.store.records import NotComputedError, Store
    st = Store(results)
    first = pc.precursor_study(TINY, store=st)
    forced = pc.precursor_study(TINY, store=st, force=True)    # deterministic: same bits
    assert all(np.array_equal(first[k], forced[k]) for k in first)
    monkeypatch.setenv("THESIS_REPRO_NO_COMPUTE", "1")
    with pytest.raises(NotComputedError, match="ch4_precursor"):
        pc.precursor_study(TINY, store=st, force=True)
    with pytest.raises(NotComputedError, match=r"ch4_precursor .*'seed': 5"):
        pc.precursor_study(pc.StudySpec("hertz0", 16, 5, 1e-3, 0.05, 1e-5), store=st)
    with pytest.raises(ValueError, match="spec.kind"):
        pc.precursor_study(pc.StudySpec("hooke", 16, 5, 1e-3, 0.05, 1e-5), store=st)
