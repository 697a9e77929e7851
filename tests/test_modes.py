"""Unit tests of thesis_repro.analysis.modes: eigen-decomposition conventions, DOS bins, psi, p_n."""
import numpy as np
import pytest
import scipy.sparse as sp

import thesis_repro as tr
from thesis_repro.analysis import matrices as mx
from thesis_repro.analysis import modes as md


@pytest.fixture(scope="module")
def packing():
    snaps = tr.prepare(32, [0.90], tr.ContactModel(normal="hertz"), seed=7, increment=2e-2,
                       tol_intermediate=1e-10)
    p = snaps[0.90]
    tr.switch_on_friction(p)
    return p


def _J(p, kt):
    return mx.jacobian(p, tr.thesis_hertz(kt)).toarray()


def test_eigh_and_eig_agree_on_symmetric_J(packing):
    J = _J(packing, 1e-2)
    m = md.mass_vector(packing)
    a = md.eigenmodes(J, m)
    b = md.eigenmodes(J, m, symmetric=False)
    assert a.method == "eigh" and b.method == "eig"
    # both are backward stable: eigenvalues agree to a few eps * ||M^-1 J||
    scale = np.abs(a.lam).max()
    assert np.allclose(a.lam, np.real(b.lam), atol=1e-12 * scale, rtol=0)
    for mo in (a, b):
        G = mo.L.conj().T @ mo.R
        assert np.abs(G - np.eye(G.shape[0])).max() < 1e-9   # biorthonormal <L_m|R_n> = delta
        assert mo.residual < 1e-12                           # ||J R - lam M R|| / (||J|| |R|)


def test_generalized_left_right_eigenvectors_nonsymmetric():
    rng = np.random.default_rng(0)
    n = 12
    A = rng.normal(size=(n, n))
    J = A @ A.T + 0.3 * rng.normal(size=(n, n))       # nonsymmetric, real spectrum likely
    m = rng.uniform(0.5, 2.0, n)
    mo = md.eigenmodes(J, m)
    assert mo.method == "eig"
    R, L, lam = mo.R, mo.L, mo.lam
    Minv = np.diag(1 / m)
    assert np.allclose(J @ R, (m[:, None] * R) * lam[None, :], atol=1e-10)
    assert np.allclose(L.conj().T @ (Minv @ J), lam[:, None] * L.conj().T, atol=1e-10)
    assert np.allclose(L.conj().T @ R, np.eye(n), atol=1e-10)


def test_translations_are_zero_modes(packing):
    J = _J(packing, 1e-4)
    mo = md.eigenmodes(J, md.mass_vector(packing))
    # at least the two translations fall below the zero-mode threshold (lambda t0^2/m <= 1e-12)
    assert (~mo.included()).sum() >= 2
    assert np.sort(np.abs(mo.lam))[:2].max() < 1e-12


def test_log_bins_follow_thesis_recursion():
    e = md.log_bin_edges()
    assert e.size == 61 and e[0] == 0.0
    s = np.arange(60)
    assert np.allclose(np.diff(e), 2.0 ** s * 8.67e-18, rtol=1e-12)
    assert 9.9 < e[-1] < 10.1       # (2^60 - 1) * 8.67e-18 = 9.996


def test_dos_normalisation_counts_all_modes():
    om = np.array([1e-3, 2e-3, 0.5, 0.6, 1.0])
    D = md.density_of_states(om, 10)
    e = md.log_bin_edges()
    assert np.isclose(np.sum(D * np.diff(e)), 5 / 10)     # 5 kept of 10 modes
    # two samples pool their counts
    D2 = md.density_of_states([om, om], [10, 10])
    assert np.allclose(D2, D)


def test_binned_average_zero_in_empty_bins():
    om = np.array([1e-3, 1.1e-3, 0.5])
    v = np.array([1.0, 0.0, 0.25])
    avg = md.binned_average(om, v)
    e = md.log_bin_edges()
    k = np.searchsorted(e, 1e-3) - 1
    assert np.isclose(avg[k], 0.5)
    assert np.count_nonzero(avg) == 2


def test_participation_measures():
    n = 10
    loc = np.zeros((3 * n, 1))
    loc[4] = 1.0                       # one grain
    ext = np.ones((3 * n, 1))          # all grains equally
    assert np.isclose(md.participation_ratio(loc)[0], 1 / n)
    assert np.isclose(md.participation_ratio(ext)[0], 1.0)
    pt, pr = md.participation_fractions(ext * 7.0)
    assert np.isclose(pt[0], 2 / 3) and np.isclose(pr[0], 1 / 3)
    assert np.isclose(pt[0] + pr[0], 1.0)


def test_spectrum_sparse_input(packing):
    J = mx.jacobian(packing, tr.thesis_hertz(1.0))
    assert sp.issparse(J)
    s, mo = md.spectrum(J, md.mass_vector(packing), keep_vectors=True)
    assert s.method == "eigh" and np.all(np.isfinite(s.lam))
    assert np.allclose(s.psi_t + s.psi_r, 1.0)


@pytest.mark.parametrize("bad", [dict(mass=np.ones(5)), dict(mass=-np.ones(6)),
                                 dict(sym_tol=-1.0)])
def test_bad_input(bad):
    with pytest.raises(ValueError):
        md.eigenmodes(np.eye(6), **bad)


def test_bad_bins_and_shapes():
    with pytest.raises(ValueError):
        md.log_bin_edges(0)
    with pytest.raises(ValueError):
        md.participation_ratio(np.ones((4, 2)))
    with pytest.raises(ValueError):
        md.eigenmodes(np.ones((3, 4)))


def test_sparse_dense_input_and_optional_left_vectors(packing):
    """eigenmodes gives the same spectrum from a sparse or a dense J (both kept sparse for the
    scaling and the residual), and left=False skips L for eigh and eig alike; spectrum's
    one-pass psi and p_n equal the public functions on the unit right vectors."""
    Js = mx.jacobian(packing, tr.thesis_hertz(1e-2))
    m = md.mass_vector(packing)
    a = md.eigenmodes(Js, m)
    b = md.eigenmodes(Js.toarray(), m)
    scale = np.abs(a.lam).max()
    # same matrix, same LAPACK driver: identical up to a few eps * max|lambda|
    assert np.allclose(a.lam, b.lam, atol=1e-12 * scale, rtol=0)
    for sym in (True, False):
        c = md.eigenmodes(Js, m, symmetric=sym, left=False)
        assert c.L is None and c.R is not None and c.residual < 1e-12
        assert np.allclose(np.sort(np.real(c.lam)), a.lam, atol=1e-12 * scale, rtol=0)
    s, mo = md.spectrum(Js, m, keep_vectors=True)
    Ru = mo.unit_right()
    pt, pr = md.participation_fractions(Ru)
    assert np.allclose(s.psi_t, pt, atol=1e-14) and np.allclose(s.psi_r, pr, atol=1e-14)
    assert np.allclose(s.p, md.participation_ratio(Ru), rtol=1e-12)
