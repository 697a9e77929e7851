"""A result store written before the store became the one record path is still read.

``tests/data/store_cd3ceca`` holds the records that the package at commit cd3ceca wrote for a
tiny Chapter 3 grid (N = 8, phi = 0.86, k_T/k_N = 0 and 1e-4, seed 1, Phi = 1e-2) and a short
Chapter 4 run (N = 8 harmonic, seed 1, gamma to 0.003): ``ch3_packing`` in the short packing
layout (keys L, gamma, skin), ``ch3_sample``, ``ch4_start`` and ``ch4_aqs`` in the full layout
(``scal``, ``qref``).  Read with computing switched off, every public entry point serves them
unchanged (compared with the raw ``.npz`` read by numpy alone), except the Chapter 3 analyses
with spectra, whose schema has changed since; recomputed into an empty store they come out as
the same physics (docs/store.md)."""
import shutil
from pathlib import Path

import numpy as np
import pytest

from thesis_repro.studies import ch3_spectra as ch3, ch4_aqs as ch4_runs
from thesis_repro.analysis.rattlers import touching_pairs
from thesis_repro.store.records import NotComputedError, Store

DATA = Path(__file__).resolve().parent / "data" / "store_cd3ceca"
CH3 = dict(n=8, phis=(0.86,), kts=(0.0, 1e-4), seeds=(1,))
OPTS = dict(spectra=True, rigidity=True)
CH3_ARGS = dict(increment=1e-2, tol_intermediate=1e-10, **OPTS)
CH4 = ("harmonic", 8, 1, 0.003)


def _raw(unit: str, key: str) -> dict:
    with np.load(DATA / unit / f"{key}.npz", allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


@pytest.fixture
def old(tmp_path):
    """A copy of the old store, read-only for the package (computing off)."""
    shutil.copytree(DATA, tmp_path / "old")
    return Store(tmp_path / "old", compute=False)


def test_old_ch3_records_are_served_unchanged(old):
    """The packings are served unchanged; the old analyses with spectra are not served, since
    their backbone (``nr_``) spectrum was made by deleting the rattlers' coordinates only
    (schema 3), where the present one removes the rattlers with their contacts (schema 4)."""
    with pytest.raises(NotComputedError, match="2 of 2 units of 'ch3_sample'"):
        ch3.run(*CH3.values(), store=old, **CH3_ARGS)
    packs = ch3.prepare_packings(8, (0.86,), (1,), increment=1e-2, tol_intermediate=1e-10,
                                 store=old)
    raw = _raw(ch3.PACKING_UNIT, old.keys(ch3.PACKING_UNIT)[0])
    p = packs[(1, 0.86)]
    assert "scal" not in raw                                  # the short layout
    assert np.array_equal(p.q, raw["q"]) and p.L == float(raw["L"])
    assert np.array_equal(p.contacts.xi, raw["xi"]) and np.array_equal(p.contacts.pi, raw["pi"])


def test_old_ch4_records_are_served_unchanged(old):
    r = ch4_runs.coarse_run(*CH4, store=old)
    raw = _raw(ch4_runs.RUN_UNIT, old.keys(ch4_runs.RUN_UNIT)[0])
    for k, v in r.records.items():
        assert np.array_equal(v, raw["rec_" + k], equal_nan=True), k
    assert np.array_equal(r.packing.q, raw["final_q"])
    s = ch4_runs.start_packing("harmonic", 8, 1, store=old)
    assert np.array_equal(s.q, _raw(ch4_runs.START_UNIT, old.keys(ch4_runs.START_UNIT)[0])["q"])


def test_recomputed_records_are_the_same_physics(old, tmp_path):
    """Recomputed by the present code into an empty store.  Tolerance: on the platform that
    wrote the data (x86-64, numpy 2.4, OpenBLAS) the records are equal bit for bit; another
    BLAS changes the last bits of the eigen-solver: rtol 1e-9, and atol 1e-7 [1/t0] for the
    frequencies of the zero modes, which carry sqrt(eps * lambda_max) ~ 1e-8 of round-off.  A
    zero mode whose eigenvalue rounds below 0 has omega = NaN; it is compared as omega = 0 (its
    value within that round-off), since which side of 0 it falls on is round-off too.  The
    backbone spectrum is compared where no rattler touches the backbone (there the two
    definitions are the same matrix)."""
    new = Store(tmp_path / "new", compute=True)
    S = ch3.run(*CH3.values(), store=new, **CH3_ARGS)
    O = {}
    for key in old.keys(ch3.SAMPLE_UNIT):
        rec = _raw(ch3.SAMPLE_UNIT, key)
        O[(0.86, float(rec["kt"]), 1)] = rec            # the packing's phi carries round-off
    assert O.keys() == S.keys()
    packs = ch3.prepare_packings(8, (0.86,), (1,), increment=1e-2, tol_intermediate=1e-10,
                                 store=old)
    pi, pj = touching_pairs(packs[(1, 0.86)])
    for g in O:
        rat = np.asarray(O[g]["rattler"], bool)
        keys = ("omega", "GA", "GNA_direct") + (() if np.any(rat[pi] != rat[pj])
                                                 else ("nr_omega",))
        for k in keys:
            s_, o_ = np.asarray(S[g][k], float), np.asarray(O[g][k], float)
            if k in ("omega", "nr_omega"):
                s_, o_ = np.nan_to_num(s_, nan=0.0), np.nan_to_num(o_, nan=0.0)
            np.testing.assert_allclose(s_, o_, rtol=1e-9, atol=1e-7, err_msg=f"{g} {k}")
    r = ch4_runs.coarse_run(*CH4, store=new)
    ro = ch4_runs.coarse_run(*CH4, store=old)
    for k in ("gamma", "sigma", "g_th", "lambda_min", "contacts"):
        np.testing.assert_allclose(r.records[k], ro.records[k], rtol=1e-9, atol=1e-12,
                                   err_msg=k)
