"""Chapter 3 rigidity claims C7-C10, C12 and the zero modes C21 (SPEC §5).

G in units G* = k_N d^{1/2}.  Theory: G = G_A + G_NA with G_NA from the sparse direct solve of
J u = b (SPEC §3; identical to the eigen-expansion of M^{-1} J to ~1e-12, tests/test_rigidity.py).
Simulation: step strain Delta gamma = 1e-6 and FIRE relaxation to |F~| < F_Th = 1e-14 (Eq. 3.18).
"""
import numpy as np
import pytest

import ch3_data
from thesis_repro import ch3, matrices as mx
from thesis_repro.model import thesis_hertz


@pytest.fixture(scope="module")
def S(scale):
    return ch3_data.samples(scale)


@pytest.fixture(scope="module")
def P(scale):
    return ch3_data.params(scale)


def _frictional(S):
    return {k: r for k, r in S.items() if k[1] > 0}


def test_C7_theory_matches_simulation(S):
    """C7 (Fig. 3.10): theory G (3.41) equals simulated G (3.18).  Tolerance per sample:
    |G_th - G_sim| <= 1e-6 G* + 1e-4 |G| — the relaxation stops at F_Th, leaving a displacement
    error F_Th/lambda_min ~ 1e-14/1e-8 = 1e-6 (lambda_min ~ omega_R^2 at k_T/k_N = 1e-8) against a
    non-affine displacement Delta gamma |u| ~ 1e-6 |u|, i.e. up to ~1e-6 G* in G for modes
    coupled to the stress; plus O(Delta gamma) nonlinearity (1e-6 relative).  The thesis's
    printed J~ formula (3.38-3.39, 3.46) is reported alongside: it fails at large k_T/k_N."""
    worst = 0.0
    rows = []
    for (phi, kt, seed), r in sorted(S.items()):
        g_th, g_sim = float(r["G_direct"]), float(r["G_sim"])
        err = abs(g_th - g_sim)
        tol = 1e-6 + 1e-4 * abs(g_sim)
        worst = max(worst, err / tol)
        assert err <= tol, (f"phi={phi} kt={kt:g} seed={seed}: G_th={g_th:.8g} G_sim={g_sim:.8g} "
                            f"|diff|={err:.2e} > {tol:.2e}")
        if kt > 0:
            rows.append((kt, abs(float(r["G_thesis_339"]) - g_sim) / abs(g_sim),
                         abs(float(r["G_thesis_C"]) - g_sim) / abs(g_sim)))
    rows = np.array(rows)
    for kt in np.unique(rows[:, 0]):
        sel = rows[rows[:, 0] == kt]
        print(f"C7 k_T/k_N={kt:g}: printed-J~ relative error of G: (3.39) max "
              f"{sel[:, 1].max():.2e}, (C.8-C.10) max {sel[:, 2].max():.2e}")
    # the printed formula is exact only where the rotational blocks do not matter
    big = rows[rows[:, 0] >= 1.0]
    assert big[:, 1].max() > 1e-2, "printed J~ (3.39) unexpectedly agrees at large k_T"


def test_C8_G_independent_of_kt_and_continuous(S, P):
    """C8 (Fig. 3.11): G independent of k_T/k_N for k_T/k_N <= 1e-4 and continuous to the
    frictionless value.  Per sample, |G(1e-4) - G(1e-8)| and |G(1e-8) - G(0)| are compared with
    the seed-to-seed spread of G (the only scale against which 'independent' is meaningful):
    both must be < 0.05 std_seeds(G)."""
    for phi in P["phis"]:
        g0 = ch3.per_seed(S, phi, 0.0, "G_direct")
        g8 = ch3.per_seed(S, phi, 1e-8, "G_direct")
        g4 = ch3.per_seed(S, phi, 1e-4, "G_direct")
        spread = np.std(g8, ddof=1)
        d84 = np.abs(g4 - g8).max()
        d08 = np.abs(g8 - g0).max()
        print(f"C8 phi={phi}: G(0)={g0.mean():.5g}, G(1e-8)={g8.mean():.5g}, G(1e-4)="
              f"{g4.mean():.5g}; max|G(1e-4)-G(1e-8)|={d84:.2e}, max|G(1e-8)-G(0)|={d08:.2e}, "
              f"seed std {spread:.2e}")
        assert d84 < 0.05 * spread and d08 < 0.05 * spread


def test_C9_sign_change_of_GNA(scale, P):
    """C9 (Fig. 3.12): G_NA < 0 for k_T/k_N < 2, ~0 at 2, > 0 above.  Per sample the sign
    change k* is located by linear interpolation of G_NA in log k_T on the scan 1 ... 5; its
    mean and standard error over samples (both phi) give the interval mean +- 3 s.e., which is
    asserted to contain 2 (and every sample to change sign inside the scan)."""
    sc = ch3_data.scan(scale)
    kts = np.array(ch3_data.SCAN_KTS)
    ks = []
    for phi in P["phis"]:
        for seed in P["seeds"]:
            g = np.array([float(sc[(phi, float(k), seed)]["GNA_direct"]) for k in kts])
            assert g[0] < 0 < g[-1], f"phi={phi} seed={seed}: G_NA(k) = {g}"
            i = int(np.flatnonzero((g[:-1] < 0) & (g[1:] >= 0))[0])
            lk = np.log(kts[i]) + (np.log(kts[i + 1]) - np.log(kts[i])) * (-g[i]) / (g[i + 1] - g[i])
            ks.append(np.exp(lk))
    ks = np.array(ks)
    m, se = ks.mean(), ks.std(ddof=1) / np.sqrt(ks.size)
    print(f"C9: sign change of G_NA at k_T/k_N = {m:.3f} +- {se:.3f} (s.e., {ks.size} samples; "
          f"per sample {np.round(ks, 3)})")
    assert m - 3 * se <= 2.0 <= m + 3 * se, f"k* = {m:.3f} +- {se:.3f} excludes 2"


def test_C10_region_I_carries_no_rigidity(S):
    """C10 (Fig. 3.13): g_NA^I ~ 0 at k_T/k_N = 1e-8, phi = 0.90: |g_NA^I| < 1e-4 |g_NA| per
    sample (Region I modes are rotations, psi^R ~ 1 - 1e-5 (C5), whose overlap with the
    translational affine force is suppressed by that mixing)."""
    for (phi, kt, seed), r in S.items():
        if phi == 0.90 and kt == 1e-8:
            gi, gii, g = float(r["GNA_I"]), float(r["GNA_II"]), float(r["GNA_eigen"])
            print(f"C10 seed {seed}: g_I={gi:.3e} g_II={gii:.6g} g_NA={g:.6g}")
            assert abs(gi) < 1e-4 * abs(g)
            assert np.isclose(gi + gii, g, rtol=1e-10)


def test_C12_no_factorisation(S, P):
    """C12 (footnote 3): G(phi, k_T) != G0(phi) g(k_T).  Factorisation implies that
    G(phi, k_a)/G(phi, k_b) is the same at every phi.  Tested with k_a = 10, k_b = 1 (per-seed
    ratios; both frictional, so the ratio is not dominated by the near-jamming sample-to-sample
    scatter of G0 at N = 128 — G(10)/G(0) is printed too: its scatter is too large to decide
    with 3 samples): the two phi must differ by more than 3 standard errors."""
    r, r0 = {}, {}
    for phi in P["phis"]:
        g10 = ch3.per_seed(S, phi, 10.0, "G_direct")
        r[phi] = g10 / ch3.per_seed(S, phi, 1.0, "G_direct")
        r0[phi] = g10 / ch3.per_seed(S, phi, 0.0, "G_direct")
    lo, hi = min(P["phis"]), max(P["phis"])
    a, b = r[lo], r[hi]
    se = np.sqrt(a.var(ddof=1) / a.size + b.var(ddof=1) / b.size)
    print(f"C12: G(10)/G(1) = {a.mean():.4f} +- {a.std(ddof=1):.2g} (phi={lo}), "
          f"{b.mean():.4f} +- {b.std(ddof=1):.2g} (phi={hi}), difference/se = "
          f"{abs(a.mean() - b.mean()) / se:.2f}; G(10)/G(0) = {r0[lo].mean():.3g} +- "
          f"{r0[lo].std(ddof=1):.2g}, {r0[hi].mean():.3g} +- {r0[hi].std(ddof=1):.2g}")
    assert abs(a.mean() - b.mean()) > 3 * se


@pytest.mark.parametrize("kt", [1e-8, 1.0, 10.0])
def test_C21_translational_zero_modes(scale, kt):
    """C21 (App. A): J e_x = J e_y = 0 to round-off: ||J e||_inf <= 64 eps * max_i sum_j |J_ij|
    (each row sums O(z) terms of size |J_ij| with relative error eps)."""
    eps = np.finfo(float).eps
    for (seed, phi), p0 in ch3_data.packings(scale).items():
        p = ch3.with_friction(p0)
        J = mx.jacobian(p, thesis_hertz(kt))
        rowsum = np.asarray(abs(J).sum(axis=1)).ravel().max()
        for a in (0, 1):
            e = np.zeros(3 * p.n)
            e[a::3] = 1.0
            r = np.abs(J @ e).max()
            assert r <= 64 * eps * rowsum, f"seed {seed} phi {phi}: |J e| = {r:.2e}"
