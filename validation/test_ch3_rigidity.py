"""Chapter 3 rigidity claims C7-C10, C12 and the zero modes C21 (SPEC §5).

G in units G* = k_N d^{1/2}.  Theory: G = G_A + G_NA with G_NA from the sparse direct solve of
J u = b (SPEC §3; identical to the eigen-expansion of M^{-1} J to ~1e-12, tests/test_rigidity.py).
Simulation: step strain Delta gamma = 1e-6 and FIRE relaxation to |F~| < F_Th = 1e-14 (Eq. 3.18).
"""
import numpy as np
import pytest

import ch3_data
from thesis_repro.studies import ch3_spectra as ch3, estimators as es
from thesis_repro.analysis import matrices as mx
from thesis_repro.kernel.model import thesis_hertz
from thesis_repro.app.report import record_claim


@pytest.fixture(scope="module")
def S(scale):
    return ch3_data.samples(scale)


@pytest.fixture(scope="module")
def P(scale):
    return ch3_data.params(scale)


def _frictional(S):
    return {k: r for k, r in S.items() if k[1] > 0}


def test_C7_theory_matches_simulation(scale):
    """C7 (Fig. 3.10): theory G (3.41) equals simulated G (3.18).  Tolerance per sample:
    |G_th - G_sim| <= 1e-6 G* + 1e-4 |G| — the relaxation stops at F_Th, leaving a displacement
    error F_Th/lambda_min ~ 1e-14/1e-8 = 1e-6 (lambda_min ~ omega_R^2 at k_T/k_N = 1e-8) against a
    non-affine displacement Delta gamma |u| ~ 1e-6 |u|, i.e. up to ~1e-6 G* in G for modes
    coupled to the stress; plus O(Delta gamma) nonlinearity (1e-6 relative).  The thesis's
    printed J~ formula (3.38-3.39, 3.46) is reported alongside: it fails at large k_T/k_N."""
    S = {k: r for k, r in ch3_data.small(scale).items() if "G_sim" in r}   # jammed samples
    P = ch3.parameters(scale, "small")
    worst, worst_rel = 0.0, 0.0
    rows, outside = [], []
    for (phi, kt, seed), r in sorted(S.items()):
        g_th, g_sim = float(r["G_direct"]), float(r["G_sim"])
        err = abs(g_th - g_sim)
        tol = 1e-6 + 1e-4 * abs(g_sim)
        worst = max(worst, err / tol)
        worst_rel = max(worst_rel, err / abs(g_sim))
        if err > tol:
            outside.append(f"phi={phi} kt={kt:g} seed={seed}: G_th={g_th:.8g} "
                           f"G_sim={g_sim:.8g} |diff|={err:.2e} > {tol:.2e}")
        if kt > 0:
            rows.append((kt, abs(float(r["G_thesis_339"]) - g_sim) / abs(g_sim),
                         abs(float(r["G_thesis_C"]) - g_sim) / abs(g_sim)))
    rows = np.array(rows)
    record_claim("C7", measured={"max |G_th - G_sim| / G_sim": worst_rel,
                                 "max error / tolerance": worst,
                                 "samples outside the tolerance": len(outside),
                                 "printed J~ (3.39) max rel. error at k_T/k_N >= 1":
                                     float(rows[rows[:, 0] >= 1.0][:, 1].max())},
                 tolerance="|G_th - G_sim| <= 1e-6 G* + 1e-4 |G| (F_Th / lambda_min, O(Delta gamma))",
                 verdict="reproduced" if not outside else "partly reproduced",
                 figures=["fig_3_10"],
                 note="; ".join(outside[:3]),
                 headline=f"max |G_th - G_sim| / G_sim = {worst_rel:.1e} over {len(S)} samples x "
                          f"(phi, k_T/k_N), {len(outside)} outside the tolerance (max "
                          f"{worst:.1f} x); the printed J~ of Eq. (3.39) misses by up to "
                          f"{rows[rows[:, 0] >= 1.0][:, 1].max():.0%} at k_T/k_N >= 1",
                 thesis="theory and simulation agree (Fig. 3.10; no number)",
                 scale=scale, N=P["n"], samples=len(P["seeds"]))
    for kt in np.unique(rows[:, 0]):
        sel = rows[rows[:, 0] == kt]
        print(f"C7 k_T/k_N={kt:g}: printed-J~ relative error of G: (3.39) max "
              f"{sel[:, 1].max():.2e}, (C.8-C.10) max {sel[:, 2].max():.2e}")
    # the printed formula is exact only where the rotational blocks do not matter
    big = rows[rows[:, 0] >= 1.0]
    assert big[:, 1].max() > 1e-2, "printed J~ (3.39) unexpectedly agrees at large k_T"
    assert not outside, f"{len(outside)} samples outside the tolerance, first: {outside[0]}"


def test_C8_G_independent_of_kt_and_continuous(S, P, scale):
    """C8 (Fig. 3.11): G independent of k_T/k_N for k_T/k_N <= 1e-4 and continuous to the
    frictionless value.  Per sample, |G(1e-4) - G(1e-8)| and |G(1e-8) - G(0)| are compared with
    the seed-to-seed spread of G (the only scale against which 'independent' is meaningful):
    both must be < 0.05 std_seeds(G).  Only the phi at which every sample is jammed."""
    phis = ch3_data.jammed_phis(S, P, (0.0, 1e-8, 1e-4))
    assert phis, "no phi with every sample jammed"
    for phi in phis:
        g0 = ch3.per_seed(S, phi, 0.0, "G_direct")
        g8 = ch3.per_seed(S, phi, 1e-8, "G_direct")
        g4 = ch3.per_seed(S, phi, 1e-4, "G_direct")
        spread = np.std(g8, ddof=1)
        d84 = np.abs(g4 - g8).max()
        d08 = np.abs(g8 - g0).max()
        print(f"C8 phi={phi}: G(0)={g0.mean():.5g}, G(1e-8)={g8.mean():.5g}, G(1e-4)="
              f"{g4.mean():.5g}; max|G(1e-4)-G(1e-8)|={d84:.2e}, max|G(1e-8)-G(0)|={d08:.2e}, "
              f"seed std {spread:.2e}")
        record_claim("C8", measured={f"max|G(1e-4)-G(1e-8)| / seed std (phi={phi})": d84 / spread,
                                     f"max|G(1e-8)-G(0)| / seed std (phi={phi})": d08 / spread},
                     tolerance="< 0.05 seed std of G", figures=["fig_3_11"],
                     verdict="reproduced" if d84 < 0.05 * spread and d08 < 0.05 * spread
                     else "not reproduced",
                     headline=f"phi = {phi}: G(0) = {g0.mean():.5g}, G(1e-8) = {g8.mean():.5g}, "
                              f"G(1e-4) = {g4.mean():.5g} G*; largest change {max(d84, d08):.1e} "
                              f"= {max(d84, d08) / spread:.1e} seed std",
                     thesis="G independent of k_T/k_N <= 1e-4, continuous to k_T = 0 (Fig. 3.11)",
                     scale=scale, N=P["n"], samples=len(g8))
        assert d84 < 0.05 * spread and d08 < 0.05 * spread


def test_C9_sign_change_of_GNA(scale, P, S):
    """C9 (Fig. 3.12): G_NA < 0 for k_T/k_N < 2, ~0 at 2, > 0 above.  Per phi and per sample
    path, the sign change k* is located by linear interpolation of G_NA in ln k_T on the scan
    1 ... 5 (thesis_repro.studies.estimators.zero_crossing).  The samples at different phi of one seed
    lie on one compression path (packings are snapshots of it, thesis_repro.studies.ch3_spectra), so they are
    not independent: the error is the standard error over seeds at each phi (independent
    paths), never over the pooled (phi, seed) values.  Asserted per phi: every sample changes
    sign inside the scan, and 2 lies within k* +- 3 s.e.  Also the phi at
    which G_NA > 0 for k_T/k_N = 10 (thesis: positive for k_T/k_N > 2 at every phi shown)."""
    sc = ch3_data.scan(scale)
    kts = np.array(ch3_data.SCAN_KTS)
    per_phi = {}
    phis = ch3_data.jammed_phis(sc, P, tuple(kts))      # every sample jammed, G solved
    assert phis, "no phi with every sample jammed"
    for phi in phis:
        ks = []
        for seed in P["seeds"]:
            g = np.array([float(sc[(phi, float(k), seed)]["GNA_direct"]) for k in kts])
            assert g[0] < 0 < g[-1], f"phi={phi} seed={seed}: G_NA(k) = {g}"
            ks.append(es.zero_crossing(kts, g))
        per_phi[phi] = (np.array(ks),) + es.mean_se(ks)
    pos10 = {phi: float(np.mean(ch3.per_seed(S, phi, 10.0, "GNA_direct") > 0))
             for phi in ch3_data.jammed_phis(S, P, (10.0,))}
    line = ", ".join(f"{m:.2f} +- {se:.2f} (phi = {phi})" for phi, (_, m, sd, se, n)
                     in per_phi.items())
    n = len(P["seeds"])
    print(f"C9 (N={P['n']}, {n} independent paths per phi, error = s.e.): {line}; per sample "
          + "; ".join(f"{phi}: {np.round(v[0], 3)}" for phi, v in per_phi.items())
          + f"; fraction G_NA(10) > 0 per phi {pos10}")
    ok = all(abs(m - 2.0) <= 3 * se for _, m, _, se, _ in per_phi.values())
    record_claim("C9", measured={f"k* (phi={phi}) [mean, sd, se]": [m, sd, se]
                                 for phi, (_, m, sd, se, _) in per_phi.items()},
                 tolerance="|k* - 2| <= 3 s.e. (over independent compression paths)",
                 verdict="reproduced" if ok else "not reproduced", figures=["fig_3_12"],
                 headline=f"G_NA changes sign at k_T/k_N = {line} (s.e. over {n} paths)",
                 thesis="G_NA ~ 0 at k_T/k_N = 2.0 (Sec. 3.4.2)",
                 scale=scale, N=P["n"], samples=n)
    allpos = [phi for phi, f in pos10.items() if f == 1.0]
    record_claim("C9", measured={f"fraction of samples with G_NA(10) > 0 (phi={phi})": f
                                 for phi, f in pos10.items()},
                 tolerance="every sample positive", figures=["fig_3_12"],
                 verdict="reproduced" if len(allpos) == len(pos10) else "partly reproduced",
                 headline=f"G_NA > 0 at k_T/k_N = 10 in every sample at phi = "
                          f"{', '.join(str(p) for p in allpos) or 'none'} (of {list(P['phis'])})",
                 thesis="G_NA > 0 for k_T/k_N > 2 over the whole phi range 0.83-0.90 (Fig. 3.12)",
                 scale=scale, N=P["n"], samples=n)
    for phi, (ks, m, sd, se, _) in per_phi.items():
        assert abs(m - 2.0) <= 3 * se, f"phi={phi}: k* = {m:.3f} +- {se:.3f} excludes 2"


def test_C10_region_I_carries_no_rigidity(S, P, scale):
    """C10 (Fig. 3.13): g_NA^I ~ 0 at k_T/k_N = 1e-8, phi = 0.90: |g_NA^I| < 1e-4 |g_NA| per
    sample (Region I modes are rotations, psi^R ~ 1 - 1e-5 (C5), whose overlap with the
    translational affine force is suppressed by that mixing)."""
    fr = [abs(float(r["GNA_I"])) / abs(float(r["GNA_eigen"])) for (phi, kt, seed), r in S.items()
          if phi == 0.90 and kt == 1e-8]
    record_claim("C10", measured={"max |g_NA^I / g_NA|": float(max(fr))},
                 tolerance="< 1e-4 per sample (psi^R mixing ~ 1e-5)", figures=["fig_3_13"],
                 verdict="reproduced" if max(fr) < 1e-4 else "not reproduced",
                 headline=f"|g_NA^I / g_NA| <= {max(fr):.1e} at phi = 0.90, k_T/k_N = 1e-8",
                 thesis="g_NA^I almost zero (Fig. 3.13)", scale=scale, N=P["n"],
                 samples=len(fr))
    for (phi, kt, seed), r in S.items():
        if phi == 0.90 and kt == 1e-8:
            gi, gii, g = float(r["GNA_I"]), float(r["GNA_II"]), float(r["GNA_eigen"])
            print(f"C10 seed {seed}: g_I={gi:.3e} g_II={gii:.6g} g_NA={g:.6g}")
            assert abs(gi) < 1e-4 * abs(g)
            assert np.isclose(gi + gii, g, rtol=1e-10)


def test_C12_no_factorisation(S, P, scale):
    """C12 (footnote 3): G(phi, k_T) != G0(phi) g(k_T).  Factorisation implies that
    G(phi, k_a)/G(phi, k_b) is the same at every phi.  Tested with k_a = 10, k_b = 1 (per-seed
    ratios; both frictional, so the ratio is not dominated by the near-jamming sample-to-sample
    scatter of G0 at N = 128 — G(10)/G(0) is printed too: its scatter is too large to decide
    with 3 samples): the two phi must differ by more than 3 standard errors."""
    r, r0 = {}, {}
    phis = ch3_data.jammed_phis(S, P, (0.0, 1.0, 10.0))     # every sample jammed
    assert len(phis) >= 2, f"fewer than two phi with every sample jammed: {phis}"
    for phi in phis:
        g10 = ch3.per_seed(S, phi, 10.0, "G_direct")
        r[phi] = g10 / ch3.per_seed(S, phi, 1.0, "G_direct")
        r0[phi] = g10 / ch3.per_seed(S, phi, 0.0, "G_direct")
    lo, hi = min(phis), max(phis)
    a, b = r[lo], r[hi]
    se = np.sqrt(a.var(ddof=1) / a.size + b.var(ddof=1) / b.size)
    print(f"C12: G(10)/G(1) = {a.mean():.4f} +- {a.std(ddof=1):.2g} (phi={lo}), "
          f"{b.mean():.4f} +- {b.std(ddof=1):.2g} (phi={hi}), difference/se = "
          f"{abs(a.mean() - b.mean()) / se:.2f}; G(10)/G(0) = {r0[lo].mean():.3g} +- "
          f"{r0[lo].std(ddof=1):.2g}, {r0[hi].mean():.3g} +- {r0[hi].std(ddof=1):.2g}")
    z = abs(a.mean() - b.mean()) / se
    record_claim("C12", measured={f"G(10)/G(1) phi={lo}": [float(a.mean()), float(a.std(ddof=1))],
                                  f"G(10)/G(1) phi={hi}": [float(b.mean()), float(b.std(ddof=1))],
                                  "difference / s.e.": float(z)},
                 tolerance="difference > 3 s.e.", figures=["fig_3_11"],
                 verdict="reproduced" if z > 3 else "not reproduced",
                 headline=f"G(10)/G(1) = {a.mean():.4f} (phi = {lo}) vs {b.mean():.4f} "
                          f"(phi = {hi}): {z:.1f} s.e. apart",
                 thesis="G does not factorise as G0(phi) g(k_T/k_N) (footnote 3; no number)",
                 scale=scale, N=P["n"], samples=a.size)
    assert abs(a.mean() - b.mean()) > 3 * se


@pytest.mark.parametrize("kt", [1e-8, 1.0, 10.0])
def test_C21_translational_zero_modes(scale, kt):
    """C21 (App. A): J e_x = J e_y = 0 to round-off: ||J e||_inf <= 64 eps * max_i sum_j |J_ij|
    (each row sums O(z) terms of size |J_ij| with relative error eps)."""
    eps = np.finfo(float).eps
    worst = 0.0
    packs = ch3_data.packings(scale)
    for (seed, phi), p0 in packs.items():
        p = ch3.with_friction(p0)
        J = mx.jacobian(p, thesis_hertz(kt))
        rowsum = np.asarray(abs(J).sum(axis=1)).ravel().max()
        for a in (0, 1):
            e = np.zeros(3 * p.n)
            e[a::3] = 1.0
            r = np.abs(J @ e).max()
            worst = max(worst, r / (eps * rowsum))
            assert r <= 64 * eps * rowsum, f"seed {seed} phi {phi}: |J e| = {r:.2e}"
    record_claim("C21", measured={f"max |J e| / (eps max row sum) (k_T/k_N={kt:g})": worst},
                 tolerance="<= 64", verdict="reproduced",
                 headline=f"|J e_x|, |J e_y| <= {worst:.1f} eps x max row sum (k_T/k_N = {kt:g})",
                 thesis="J e_x = J e_y = 0 exactly (App. A)", scale=scale,
                 N=next(iter(packs.values())).n, samples=len({s for s, _ in packs}))
