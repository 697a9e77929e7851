"""Protocols: reproducibility from the seed (bit for bit), and what the protocols promise about
the state they return (Sec. 2.3, SPEC §2)."""
from __future__ import annotations

import numpy as np
import pytest

import thesis_repro as tr
from thesis_repro import ContactModel
from thesis_repro.protocols.prepare import F_TH, compress, random_start, residual

HERTZ = ContactModel(normal="hertz", kt=0.0)


def _make(seed):
    p = random_start(32, HERTZ, seed=seed)
    snaps = compress(p, HERTZ, [0.84, 0.86], increment=1e-2)
    return p, snaps


def _arrays(p):
    return [p.q, p.v, p.diam, p.mass, p.inertia, np.array([p.L, p.gamma]),
            p.contacts.pi, p.contacts.pj, p.contacts.xi, p.contacts.touch]


@pytest.fixture(scope="module")
def runs():
    return _make(7), _make(7), _make(8)


def test_same_seed_gives_bitwise_identical_packings(runs):
    (pa, sa), (pb, sb), _ = runs
    for x, y in zip(_arrays(pa), _arrays(pb)):
        assert np.array_equal(x, y)
    assert list(sa) == list(sb) == [0.84, 0.86]
    for phi in sa:
        for x, y in zip(_arrays(sa[phi][0]), _arrays(sb[phi][0])):
            assert np.array_equal(x, y)
        assert sa[phi][1].iterations == sb[phi][1].iterations
        assert sa[phi][1].residual == sb[phi][1].residual


def test_different_seeds_differ(runs):
    (pa, _), _, (pc, _) = runs
    assert not np.array_equal(pa.q, pc.q)
    # the random start itself already differs
    assert not np.array_equal(tr.new_packing(32, 0.6, seed=7).q, tr.new_packing(32, 0.6, seed=8).q)


def test_snapshots_are_force_balanced_copies_at_the_targets(runs):
    (pa, sa), _, _ = runs
    for phi, (snap, st) in sa.items():
        assert snap.phi == pytest.approx(phi, abs=1e-12)
        assert st.converged and residual(snap, HERTZ) < F_TH
        assert snap.q is not pa.q
    assert pa.phi == pytest.approx(0.86, abs=1e-12)


def test_random_start_has_no_overlap():
    """Below jamming, |F| < F_Th means no overlap beyond ~ (F_Th / k_N)^{2/3} ~ 5e-10 d."""
    p = random_start(32, HERTZ, seed=3)
    assert p.phi == pytest.approx(0.6, abs=1e-12)
    _, obs = tr.evaluate_forces(p, HERTZ)
    i, j = np.triu_indices(p.n, 1)
    rx, ry, _ = tr.kernel.geometry.pair_separation(p.q, i, j, p.L, p.gamma)
    xn = 0.5 * (p.diam[i] + p.diam[j]) - np.hypot(rx, ry)
    assert xn.max() < 1e-9


def test_switch_on_friction_and_step_strain():
    p = tr.new_packing(16, 0.8, seed=1)
    p.q[:, 2] = 0.3
    p.v[:] = 1.0
    p.ensure_contacts()
    p.contacts.xi[:] = 0.1
    p.contacts.touch[:] = 1
    tr.switch_on_friction(p)
    assert np.all(p.q[:, 2] == 0) and np.all(p.v == 0)
    assert np.all(p.contacts.xi == 0) and np.all(p.contacts.touch == 0)
    q0 = p.q.copy()
    p.contacts.xi[:] = 0.05
    tr.step_strain(p, 1e-3)
    np.testing.assert_array_equal(p.q[:, 0], q0[:, 0] + 1e-3 * q0[:, 1])
    assert p.gamma == 1e-3 and np.all(p.contacts.xi == 0.05)   # xi_T untouched


def test_compress_fire_newton_snapshots_are_force_balanced():
    """The fast relaxer of the preparation path ends every snapshot at F_Th, like FIRE."""
    m = tr.ContactModel("hertz")
    p = tr.random_start(32, m, seed=11)
    snaps = tr.compress(p, m, [0.86, 0.90], increment=2e-3, relaxer="fire+newton")
    for phi, (s, st) in snaps.items():
        assert st.converged and tr.residual(s, m) < tr.F_TH, (phi, st)
        assert abs(s.phi - phi) < 1e-12
    with pytest.raises(ValueError, match="relaxer"):
        tr.compress(tr.random_start(16, m, seed=1), m, [0.7], relaxer="newton")


def test_ch3_store_keys_name_the_relaxer(monkeypatch):
    """The relaxer of the thesis's path (F_Th after every increment) is part of the record keys
    when it is not FIRE; FIRE paths keep the key they had before the option existed, so a
    record is never reused across relaxers."""
    from thesis_repro.studies import ch3_spectra as ch3
    from thesis_repro.store.records import unit_key
    quick = ch3.packing_params(128, (0.86, 0.90), 1, 1e-2, 1e-10, 0.86)
    assert "relaxer" not in quick and ch3.prep_relaxer(1e-10) == "fire"
    keys = {}
    for relaxer in ("fire", "fire+newton"):
        monkeypatch.setattr(ch3, "PREP_RELAXER_THESIS_PATH", relaxer)
        assert ch3.prep_relaxer(None) == relaxer
        pp = ch3.packing_params(1024, (0.83, 0.90), 1, 1e-4, None, 0.83)
        sp = ch3.sample_params(1024, 0.83, 1.0, 1, {}, 1e-4, None, (0.83, 0.90))
        if relaxer == "fire":
            assert "relaxer" not in pp and "relaxer" not in sp["packing"]
        else:
            assert pp["relaxer"] == sp["packing"]["relaxer"] == relaxer
        keys[relaxer] = (unit_key(ch3.PACKING_UNIT, pp), unit_key(ch3.SAMPLE_UNIT, sp))
    assert keys["fire"][0] != keys["fire+newton"][0] and keys["fire"][1] != keys["fire+newton"][1]
