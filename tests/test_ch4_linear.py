"""thesis_repro.studies.appJ_g0.g0_table through the result store: one record per table (parameters,
status and provenance in its sidecar), computed once and loaded to the bit afterwards, and a
NotComputedError naming the unit under THESIS_REPRO_NO_COMPUTE=1."""
import json

import numpy as np
import pytest

from thesis_repro.studies import appJ_g0 as ch4_linear
from thesis_repro.store.records import NotComputedError, Store

#: a tiny table: one N = 16 packing at phi = 0.90, two k_T/k_N (~6 s on 2 shared cores)
TINY = dict(n=16, seed=3, phis=(0.90,), kts=(0.1, 1.0))


@pytest.fixture
def store(tmp_path, monkeypatch):
    monkeypatch.setenv("THESIS_REPRO_RESULTS", str(tmp_path))
    monkeypatch.delenv("THESIS_REPRO_NO_COMPUTE", raising=False)
    return Store(tmp_path)


def test_one_record_computed_once_then_loaded(store, monkeypatch):
    new = ch4_linear.g0_table(**TINY, store=store)
    monkeypatch.setenv("THESIS_REPRO_NO_COMPUTE", "1")       # the second call must not compute
    again = ch4_linear.g0_table(**TINY, store=store)
    assert (store.computed, store.loaded) == (1, 1)
    assert list(new) == list(again) == ["phi", "kt", "G_sim", "G_hessian", "G_jacobian",
                                        "contacts", "lambda_min"]
    for k in new:
        assert new[k].dtype == again[k].dtype and np.array_equal(new[k], again[k]), k
    sidecars = list((store.root / ch4_linear.G0_UNIT).glob("*.json"))
    assert len(sidecars) == 1 and not (store.root / "ch4").exists()
    meta = json.loads(sidecars[0].read_text())
    assert meta["params"] == ch4_linear.g0_params(**TINY)
    assert meta["status"]["converged"] and meta["status"]["residual"] < meta["status"]["tol"]
    assert meta["git_commit"] and meta["versions"]["numpy"] and meta["npz_sha256"]
    # App. J.2: theory and simulation agree to |g'| dgamma + F_Th / (lambda_min dgamma)
    # <= 10 * 1e-7 + 1e-14 / (0.1 * 1e-7) ~ 2e-6 k_N (lambda_min >= 0.1 k_N here)
    assert np.all(new["lambda_min"] > 0.1)
    assert np.max(np.abs(new["G_hessian"] - new["G_sim"])) < 2e-6
    # xi_T = 0 right after friction is switched on: Hessian and kernel Jacobian give the same
    # G0 up to the round-off of two sparse solves (~1e-12 relative)
    assert np.allclose(new["G_hessian"], new["G_jacobian"], rtol=1e-10, atol=1e-12)


def test_missing_record_without_compute_names_the_unit(store, monkeypatch):
    monkeypatch.setenv("THESIS_REPRO_NO_COMPUTE", "1")
    with pytest.raises(NotComputedError, match=r"ch4_g0_table .*'seed': 11"):
        ch4_linear.g0_table(16, 11, phis=(0.9,), kts=(1.0,), store=store)
    assert not store.root.exists() or not any(store.root.iterdir())


def test_bad_input_before_the_store():
    with pytest.raises(ValueError, match="n must be >= 2"):
        ch4_linear.g0_table(1)
    with pytest.raises(ValueError, match="dgamma"):
        ch4_linear.g0_table(16, dgamma=1e-3)
