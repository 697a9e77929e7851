"""AQS driver (aqs.py): FB at every accepted state, decimal backtracking bookkeeping, resumable
bit for bit, atomic checkpoints, argument checks."""
import glob
import math
import os
from dataclasses import replace

import numpy as np
import pytest

import thesis_repro as tr
from thesis_repro.protocols import aqs


@pytest.fixture(scope="module")
def start():
    m = tr.thesis_harmonic(1.0)
    p = tr.prepare(32, [0.90], m, seed=4, increment=1e-2, tol_intermediate=1e-10,
                   relax_method="fire")[0.9]
    return m, p


# g_drop = 1e-12 k_N turns every decrease of the theory rigidity into a "plastic" step, which
# forces the decimal refinement to run many times on a short path (the bookkeeping under test).
CFG = aqs.AQSConfig(dgamma_in=1e-4, dgamma_th=1e-6, gamma_max=2e-3, g_drop=1e-12,
                    jacobian_g=False)


@pytest.fixture(scope="module")
def full_run(start):
    m, p = start
    return aqs.run_aqs(p, m, CFG)


def _same(a, b):
    return np.array_equal(a, b, equal_nan=True)


def test_every_accepted_state_is_force_balanced(full_run):
    R = full_run.records
    assert full_run.finished
    assert np.all(R["residual"] < tr.F_TH)
    assert R["gamma"][-1] >= CFG.gamma_max - 0.5 * CFG.dgamma_th


def test_backtracking_bookkeeping(full_run):
    R = full_run.records
    dg = R["dgamma"][1:]
    # every step is dgamma_in / 10^k with 0 <= k <= levels
    k = np.log10(CFG.dgamma_in / dg)
    assert np.allclose(k, np.round(k), atol=1e-9) and k.min() >= -1e-9
    assert k.max() <= CFG.levels + 1e-9
    # gamma is the running sum of the accepted steps
    assert np.allclose(np.cumsum(dg), R["gamma"][1:] - R["gamma"][0], atol=1e-15, rtol=0)
    ev = R["event"][1:] > 0
    assert ev.sum() >= 1, "the forced criterion must produce events"
    # events are accepted only at the threshold step, and each followed by dgamma_in
    assert np.allclose(dg[ev], CFG.dgamma_th)
    after = np.flatnonzero(ev) + 1
    after = after[after < dg.size]
    assert np.allclose(dg[after], CFG.dgamma_in)
    # the plastic criterion holds on every event step (sigma drop or g drop > g_drop)
    s = R["sigma"]
    g = R["g_th"]
    i = np.flatnonzero(R["event"] > 0)
    assert np.all((s[i] - s[i - 1] < 0) | (g[i - 1] - g[i] > CFG.g_drop))
    assert len(full_run.events) == ev.sum()
    for e in full_run.events:
        sc = dict(zip(aqs.EVENT_SCALARS, e["scalars"]))
        assert math.isclose(sc["gamma_plus"] - sc["gamma_minus"], CFG.dgamma_th, rel_tol=1e-6)


def test_resume_is_bit_for_bit(start, full_run, tmp_path):
    m, p = start
    ck = str(tmp_path / "aqs.npz")
    r1 = aqs.run_aqs(p, m, CFG, checkpoint=ck, stop_after=7, checkpoint_every=3)
    assert not r1.finished and os.path.exists(ck)
    r2 = aqs.run_aqs(p, m, CFG, checkpoint=ck, checkpoint_every=3)
    assert r2.finished
    for k in aqs.RECORD_FIELDS:
        assert _same(r2.records[k], full_run.records[k]), k
    assert np.array_equal(r2.packing.q, full_run.packing.q)
    assert np.array_equal(r2.packing.contacts.xi, full_run.packing.contacts.xi)
    assert len(r2.events) == len(full_run.events)
    for a, b in zip(r2.events, full_run.events):
        assert a.keys() == b.keys()
        for k in a:
            assert _same(a[k], b[k]), k
    # atomic writes leave no temporary files behind
    assert glob.glob(str(tmp_path / "*.tmp.npz")) == []


def test_extend_is_bit_for_bit(start, full_run, tmp_path):
    """A finished run to gamma_1 continued to gamma_2 (extend_from) equals the run to gamma_2."""
    m, p = start
    short = str(tmp_path / "short.npz")
    r1 = aqs.run_aqs(p, m, replace(CFG, gamma_max=CFG.gamma_max / 2), checkpoint=short)
    assert r1.finished and r1.meta["checkpoint"] == short
    r2 = aqs.run_aqs(p, m, CFG, checkpoint=str(tmp_path / "long.npz"), extend_from=short)
    assert r2.finished
    for k in aqs.RECORD_FIELDS:
        assert _same(r2.records[k], full_run.records[k]), k
    assert np.array_equal(r2.packing.q, full_run.packing.q)
    assert len(r2.events) == len(full_run.events)
    with pytest.raises(ValueError, match="extend_from"):
        aqs.run_aqs(p, m, replace(CFG, gamma_max=CFG.gamma_max / 4),
                    checkpoint=str(tmp_path / "shorter.npz"), extend_from=short)
    with pytest.raises(ValueError, match="extend_from"):
        aqs.run_aqs(p, m, replace(CFG, gamma_max=CFG.gamma_max, dgamma_th=1e-5),
                    checkpoint=str(tmp_path / "other.npz"), extend_from=short)


def test_checkpoint_config_mismatch(start, tmp_path):
    m, p = start
    ck = str(tmp_path / "c.npz")
    cfg = aqs.AQSConfig(gamma_max=2e-4, jacobian_g=False)
    aqs.run_aqs(p, m, cfg, checkpoint=ck)
    with pytest.raises(ValueError, match="different config"):
        aqs.run_aqs(p, m, aqs.AQSConfig(gamma_max=3e-4, jacobian_g=False), checkpoint=ck)


def test_config_validation():
    with pytest.raises(ValueError, match="dgamma_th"):
        aqs.AQSConfig(dgamma_in=1e-4, dgamma_th=3e-6)
    with pytest.raises(ValueError, match="dgamma_th"):
        aqs.AQSConfig(dgamma_in=1e-4, dgamma_th=1e-3)
    with pytest.raises(ValueError, match="relaxer"):
        aqs.AQSConfig(relaxer="cg")
    with pytest.raises(ValueError, match="gamma_max"):
        aqs.AQSConfig(gamma_max=-1.0)


# ---------------------------------------------------------------------------------------------
# plastic criterion (thesis Sec. 4.2 / SPEC §2 by default; opt-in "rearrangement")
def _thesis_decision(R, g_drop):
    """The thesis's criterion written out on the records (independent of aqs.is_plastic)."""
    s, g = R["sigma"], R["g_th"]
    return (s[1:] - s[:-1] < 0) | (g[:-1] - g[1:] > g_drop)


def test_default_criterion_is_the_thesis_one(full_run):
    """Default config = thesis criterion on every accepted step: a step is accepted as an event
    exactly when the thesis's criterion holds (events only at dgamma_th, so every accepted step
    larger than dgamma_th must fail the criterion)."""
    assert aqs.AQSConfig().plastic_criterion == "thesis"
    assert CFG.plastic_criterion == "thesis"
    R = full_run.records
    dec = _thesis_decision(R, CFG.g_drop)
    assert np.array_equal(dec, R["event"][1:] > 0)
    assert dec.sum() >= 1


# N = 24, seed 2: the first stress decrease without contact change comes at gamma ~ 0.013 (a
# contact opened by the affine step and closed again by the relaxation, history reset; found by
# scanning small samples), so a short run separates the two criteria.
CFG2 = aqs.AQSConfig(dgamma_in=1e-4, dgamma_th=1e-6, gamma_max=0.0135, jacobian_g=False,
                     lambda_method="dense")


@pytest.fixture(scope="module")
def two_criteria():
    m = tr.thesis_harmonic(1.0)
    p = tr.prepare(24, [0.90], m, seed=2, increment=1e-2, tol_intermediate=1e-10,
                   relax_method="fire")[0.9]
    return {c: aqs.run_aqs(p, m, replace(CFG2, plastic_criterion=c))
            for c in aqs.PLASTIC_CRITERIA}


def test_rearrangement_criterion_on_the_records(two_criteria):
    """Both criteria decide on every accepted step exactly as written on the records; the runs
    are identical up to the first step the criteria judge differently, which is a stress decrease
    without contact change accepted as elastic under "rearrangement"."""
    th, re_ = two_criteria["thesis"], two_criteria["rearrangement"]
    for r in (th, re_):
        assert r.finished and np.all(r.records["residual"] < tr.F_TH)
    R = re_.records
    s, g = R["sigma"], R["g_th"]
    change = (R["created"][1:] + R["broken"][1:]) > 0
    dec = ((s[1:] - s[:-1] < 0) & change) | (g[:-1] - g[1:] > CFG2.g_drop)
    assert np.array_equal(dec, R["event"][1:] > 0)
    assert np.allclose(R["dgamma"][1:][R["event"][1:] > 0], CFG2.dgamma_th)
    T = th.records
    assert np.array_equal(_thesis_decision(T, CFG2.g_drop), T["event"][1:] > 0)
    # the thesis run has events that are stress decreases without any contact change
    ts = T["sigma"][1:] - T["sigma"][:-1]
    nochange = (T["created"][1:] + T["broken"][1:]) == 0
    assert np.any((T["event"][1:] > 0) & (ts < 0) & nochange)
    # first divergence of the two runs
    n = min(T["gamma"].size, R["gamma"].size)
    same = (T["gamma"][:n] == R["gamma"][:n]) & (T["sigma"][:n] == R["sigma"][:n])
    k = int(np.argmin(same))
    assert not same[k] and np.all(same[:k])
    assert R["sigma"][k] < R["sigma"][k - 1], "rearrangement accepted a stress decrease ..."
    assert R["created"][k] + R["broken"][k] == 0 and R["event"][k] == 0, "... without a contact change"
    assert R["dgamma"][k] > CFG2.dgamma_th, "... which the thesis criterion would have refined"


def test_is_plastic_decision():
    gd = 1e-2
    # sigma decreases by 1e-9, g unchanged, no contact change
    args = (1.0, 1.0 - 1e-9, 0.5, 0.5, gd)
    assert aqs.is_plastic(*args, 0, 0, "thesis")
    assert not aqs.is_plastic(*args, 0, 0, "rearrangement")
    # same decrease with a contact created / broken: plastic under both
    for c, b in ((1, 0), (0, 1), (2, 3)):
        assert aqs.is_plastic(*args, c, b, "thesis")
        assert aqs.is_plastic(*args, c, b, "rearrangement")
    # stress increase with a contact change: not plastic under either (no g drop)
    up = (1.0, 1.0 + 1e-9, 0.5, 0.5, gd)
    assert not aqs.is_plastic(*up, 1, 1, "thesis")
    assert not aqs.is_plastic(*up, 1, 1, "rearrangement")
    # g drop larger than g_drop with rising stress and no contact change: plastic under both
    gdrop = (1.0, 1.0 + 1e-9, 0.5, 0.5 - 2 * gd, gd)
    assert aqs.is_plastic(*gdrop, 0, 0, "thesis")
    assert aqs.is_plastic(*gdrop, 0, 0, "rearrangement")
    # a g drop below g_drop is not plastic
    small = (1.0, 1.0 + 1e-9, 0.5, 0.5 - 0.5 * gd, gd)
    assert not aqs.is_plastic(*small, 0, 0, "thesis")
    assert not aqs.is_plastic(*small, 0, 0, "rearrangement")
    assert not aqs.is_plastic(1.0, 1.0, 0.5, 0.5, gd, 0, 0, "thesis")   # equal stress
    with pytest.raises(ValueError, match="criterion"):
        aqs.is_plastic(*args, 0, 0, "energy")
    with pytest.raises(ValueError, match="created"):
        aqs.is_plastic(*args, -1, 0, "rearrangement")


def test_plastic_criterion_validation():
    with pytest.raises(ValueError, match="plastic_criterion.*thesis.*rearrangement"):
        aqs.AQSConfig(plastic_criterion="energy")
    assert aqs.AQSConfig(plastic_criterion="rearrangement").plastic_criterion == "rearrangement"


def test_checkpoint_remembers_the_criterion(start, tmp_path):
    """A checkpoint written under one criterion cannot be resumed or extended under the other."""
    m, p = start
    ck = str(tmp_path / "c.npz")
    cfg = aqs.AQSConfig(gamma_max=2e-4, jacobian_g=False)
    aqs.run_aqs(p, m, cfg, checkpoint=ck)
    other = replace(cfg, plastic_criterion="rearrangement")
    with pytest.raises(ValueError, match="different config"):
        aqs.run_aqs(p, m, other, checkpoint=ck)
    with pytest.raises(ValueError, match="extend_from"):
        aqs.run_aqs(p, m, replace(other, gamma_max=3e-4), checkpoint=str(tmp_path / "e.npz"),
                    extend_from=ck)
    with np.load(ck) as d:
        assert '"plastic_criterion": "thesis"' in str(d["config"])


def test_config_params_keep_default_store_keys():
    """Store parameters of a default config are those of the layout before the option (no
    plastic_criterion key); a non-default criterion is part of them."""
    from dataclasses import asdict
    d = aqs.config_params(aqs.AQSConfig())
    assert "plastic_criterion" not in d and "stall_trials" not in d and "max_events" not in d
    assert d == {k: v for k, v in asdict(aqs.AQSConfig()).items()
                 if k not in ("plastic_criterion", "stall_trials", "max_events")}
    assert aqs.config_params(aqs.AQSConfig(stall_trials=5))["stall_trials"] == 5
    assert aqs.config_params(aqs.AQSConfig(max_events=1))["max_events"] == 1
    assert aqs.AQSConfig(**d) == aqs.AQSConfig()
    r = aqs.config_params(aqs.AQSConfig(plastic_criterion="rearrangement"))
    assert r["plastic_criterion"] == "rearrangement"
    with pytest.raises(ValueError, match="config"):
        aqs.config_params({"gamma_max": 1.0})


def test_analysis_with_shared_factorizations_equals_direct(start):
    """analyze_state with the last Newton LU of the relaxation (and lambda_min's shift-invert LU)
    as approximate inverses gives the records of fresh direct solves to round-off: g to 1e-12
    k_N (condition number ~1e3 times eps), lambda_min to 1e-10 relative (ARPACK's convergence
    to machine precision of the shift-inverted spectrum)."""
    from thesis_repro.analysis import rigidity as rg
    from thesis_repro.protocols.relax import relax_to_fb
    m, p0 = start
    p = p0.copy()
    tr.step_strain(p, 1e-4)
    st = relax_to_fb(p, m, tr.F_TH)
    assert st.converged
    cfg = aqs.AQSConfig()
    ob = aqs.analyze_state(p, m, cfg, jacobian_factor=getattr(st, "jacobian_factor", None))
    g_h = rg.rigidity(p, m, matrix="hessian", stress="sym").G
    g_j = rg.rigidity(p, m, matrix="jacobian", stress="sym").G
    lam = rg.lambda_min(p, m, method="dense")
    assert abs(ob["g_th"] - g_h) < 1e-12 and abs(ob["g_th_jac"] - g_j) < 1e-12
    assert abs(ob["lambda_min"] - lam) < 1e-10 * abs(lam)


def test_event_view_names_the_stored_scalars():
    """Event names the stored scalars in the stored order; a record of the wrong length is refused."""
    assert aqs.Event._fields == aqs.EVENT_SCALARS
    ev = aqs.Event.of({"scalars": np.arange(8.0)})
    assert ev.gamma_plus == 1.0 and ev.lambda_plus == 7.0
    assert ev.drop == 2.0 - 3.0 and ev.width == 1.0 - 0.0
    with pytest.raises(ValueError, match="scalars"):
        aqs.Event.of({"scalars": np.arange(7.0)})


def test_stall_cap_stops_a_run_that_does_not_advance(start, full_run):
    """The forced criterion of CFG refines every event to Delta gamma_Th = dgamma_in / 100,
    which takes more than two trials without the strain advancing by dgamma_in: with
    stall_trials = 2 the run stops at the first such event, says where, and is not finished;
    the accepted states it has are those of the uncapped run (same steps, same order)."""
    m, p = start
    r = aqs.run_aqs(p, m, replace(CFG, stall_trials=2))
    assert not r.finished and "stalled_at" in r.meta
    assert r.meta["stall_from"] <= r.meta["stalled_at"] < CFG.gamma_max
    k = len(r.records["gamma"])
    assert k < len(full_run.records["gamma"])
    for f in ("gamma", "sigma", "residual"):
        assert _same(r.records[f], full_run.records[f][:k]), f
    assert "stalled_at" not in full_run.meta and full_run.finished


@pytest.mark.parametrize("bad", [0, -3, 2.5, True, "10"])
def test_stall_trials_validation(bad):
    with pytest.raises(ValueError, match="stall_trials"):
        aqs.AQSConfig(stall_trials=bad)


def test_max_events_stops_at_the_first_event(start, full_run):
    """With max_events = 1 the run stops right after its first event, says where, counts as
    finished, and its accepted states and event are those of the uncapped run."""
    m, p = start
    assert full_run.events, "the fixture run has events (CFG forces them)"
    r = aqs.run_aqs(p, m, replace(CFG, max_events=1))
    assert r.finished and len(r.events) == 1
    gp = aqs.Event.of(r.events[0]).gamma_plus
    assert r.meta["stopped_at_event"] == pytest.approx(gp, abs=1e-15)
    k = len(r.records["gamma"])
    assert k < len(full_run.records["gamma"])
    for f in ("gamma", "sigma", "residual"):
        assert _same(r.records[f], full_run.records[f][:k]), f
    assert np.array_equal(r.events[0]["scalars"], full_run.events[0]["scalars"])


@pytest.mark.parametrize("bad", [0, -1, 1.5, True, "2"])
def test_max_events_validation(bad):
    with pytest.raises(ValueError, match="max_events"):
        aqs.AQSConfig(max_events=bad)
