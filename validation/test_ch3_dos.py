"""Chapter 3 DOS claims C2-C6, C11, C13 (SPEC §5) at the chosen scale.

Frequencies are omega = sqrt(lambda) with lambda the eigenvalues of M^{-1} J (SPEC §3), t0 = 1;
omega_R = (k_T/k_N)^{1/2} / t0 (SPEC erratum).  Region I = modes with psi^R > 1/2, Region II =
modes with psi^T > 1/2.  Tolerances: the thesis's bins are a factor 2 wide (Sec. 3.4.1), so a
location is resolved to a factor 2; distribution comparisons use the seed-to-seed spread.
"""
import numpy as np

from thesis_repro.app.report import record_claim
import pytest

import ch3_data
from thesis_repro.studies import ch3_spectra as ch3
from thesis_repro.analysis import modes as md

PHI = 0.90


@pytest.fixture(scope="module")
def S(scale):
    return ch3_data.samples(scale)


@pytest.fixture(scope="module")
def N(scale):
    return ch3_data.params(scale)["n"]


def _modes(S, phi, kt, prefix=""):
    om, cnt = ch3.pooled(S, phi, kt, "omega", prefix)
    pr, _ = ch3.pooled(S, phi, kt, "psi_r", prefix)
    return om, pr, cnt


def _per_sample_modes(S, phi, kt, prefix=""):
    """[(omega, psi_r)] of the included modes, one entry per sample (sorted by seed)."""
    om, _ = ch3.pooled(S, phi, kt, "omega", prefix)
    pr, _ = ch3.pooled(S, phi, kt, "psi_r", prefix)
    return list(zip(om, pr))


@pytest.mark.parametrize("kt", [1e-8, 1e-4])
def test_C2_rotational_peak_at_omega_R(S, kt, N, scale):
    """C2: the low-frequency peak of D(omega) lies at omega ~ omega_R and sits in the rotational
    band.  Estimator (thesis_repro.studies.estimators.dos_peak), per sample: the maximum of D(omega) =
    f(ln omega)/omega with f a Gaussian kernel density of ln omega, bandwidth h = 0.1, over the
    modes below 10 omega_R (below the translational band at these k_T); its mean and standard
    deviation over samples are the headline; the band median (psi^R > 1/2 modes below
    10 omega_R) and the same peak with h = 0.05 and 0.2 are reported beside it (bandwidth
    dependence).  The thesis's binned D(omega) stays for the figures.  Tolerance: 'omega ~
    omega_R' is asserted as 0.5 <= peak/omega_R <= 2 for the mean (the thesis gives no number)
    and the modes within one kernel width of the peak have mean psi^R > 0.9.  Read on the
    backbone spectrum (rattlers removed with their contacts, App. D.1): at N = 1024 a rattler
    with contacts adds single-grain translational modes (p_n = 1/N) at omega t0 ~ 1e-3, inside
    Region I (the thesis's rattler modes of Fig. D.2); the psi^R near the peak of all modes is
    recorded beside it."""
    from thesis_repro.studies import estimators as es
    wR = np.sqrt(kt)
    peaks, meds, alt, psi, psi_all = [], [], {0.05: [], 0.2: []}, [], []
    for om, pr in _per_sample_modes(S, PHI, kt):
        pk = es.dos_peak(om[om < 10 * wR], es.KDE_BANDWIDTH)
        near = (om < 10 * wR) & (np.abs(np.log(om / pk)) < es.KDE_BANDWIDTH)
        psi_all.append(float(pr[near].mean()))
    for om, pr in _per_sample_modes(S, PHI, kt, "nr_"):
        low = om < 10 * wR
        pk = es.dos_peak(om[low], es.KDE_BANDWIDTH)
        peaks.append(pk / wR)
        for h in alt:
            alt[h].append(es.dos_peak(om[low], h) / wR)
        band = low & (pr > 0.5)
        meds.append(es.band_median(om[band]) / wR)
        near = low & (np.abs(np.log(om / pk)) < es.KDE_BANDWIDTH)
        psi.append(float(pr[near].mean()))
    m, sd, se, n = es.mean_se(peaks)
    mm, msd, _, _ = es.mean_se(meds)
    print(f"C2 k_T/k_N={kt:g} (N={N}, {n} samples): peak omega/omega_R = {m:.3f} +- {sd:.3f} "
          f"(sd; KDE h=0.1), h=0.05: {np.mean(alt[0.05]):.3f}, h=0.2: {np.mean(alt[0.2]):.3f}; "
          f"band median {mm:.3f} +- {msd:.3f}; psi^R near the peak >= {min(psi):.4f} "
          f"(backbone), {min(psi_all):.4f} (all modes)")
    ok = 0.5 <= m <= 2.0 and min(psi) > 0.9
    record_claim("C2", measured={f"peak omega/omega_R, KDE h=0.1 (k_T/k_N={kt:g})": [m, sd],
                                 f"peak, h=0.05 / h=0.2 (k_T/k_N={kt:g})":
                                     [float(np.mean(alt[0.05])), float(np.mean(alt[0.2]))],
                                 f"band median omega/omega_R (k_T/k_N={kt:g})": [mm, msd],
                                 f"min psi^R near the peak (k_T/k_N={kt:g})": min(psi),
                                 f"min psi^R near the peak, all modes (k_T/k_N={kt:g})":
                                     min(psi_all)},
                 tolerance="0.5 <= mean peak/omega_R <= 2; psi^R > 0.9 within h of the peak",
                 verdict="reproduced" if ok else "not reproduced", figures=["fig_3_2", "fig_3_3"],
                 headline=f"peak of D at omega/omega_R = {m:.2f} +- {sd:.2f} (sd over samples, "
                          f"KDE on ln omega, h = 0.1, backbone) at k_T/k_N = {kt:g}, "
                          f"phi = {PHI}; psi^R near it >= {min(psi):.3f} (backbone), "
                          f"{min(psi_all):.3f} (all modes)",
                 thesis="peak at omega ~ omega_R for small k_T/k_N (Sec. 3.4.1; no number)",
                 scale=scale, N=N, samples=n)
    assert 0.5 <= m <= 2.0, f"peak at omega/omega_R = {m:.3g} +- {sd:.2g} (k_T/k_N = {kt:g})"
    assert min(psi) > 0.9, f"psi^R = {min(psi):.3f} near the peak (k_T/k_N = {kt:g})"


def _cdf(om, wR, xs, nmodes):
    return np.array([[np.sum((o / wR > 0.1) & (o / wR <= x)) / n for x in xs]
                     for o, n in zip(om, nmodes)])


@pytest.mark.parametrize("kt", [1e-4, 1e-2])
def test_C3_scaled_dos_collapses(S, kt, N, scale):
    """C3: omega_R D(omega) vs omega/omega_R is k_T-independent on 0.1 < omega/omega_R < 2.
    Compared through the cumulative count per 3N modes, C(x) = #(0.1 < omega/omega_R <= x)/3N
    (the integral of the scaled DOS, free of bin-placement effects), against k_T/k_N = 1e-8.
    Tolerance: 3 x the seed-to-seed standard error of the difference, plus one mode (1/3N).

    Measured at N = 128: at k_T/k_N = 1e-4 the collapse is exact within the spread over the
    whole window; at 1e-2 it holds only below the bottom of the translational band,
    omega < omega_II,min (lowest psi^T > 1/2 frequency at k_T/k_N = 1e-8), where the rotational
    band cannot hybridise with translational modes; above it the scaled count deviates by a few
    percent of all modes (printed) — the thesis's collapse up to omega/omega_R = 2 at 1e-2 is not
    reproduced at this N.  Read on the backbone spectrum (rattlers removed with their contacts):
    the single-grain rattler modes at omega t0 ~ 1e-3 (N = 1024) would otherwise set
    omega_II,min and count in Region I (test_C2)."""
    xs = np.geomspace(0.1, 2.0, 25)
    om_r, pr_r, n_r = _modes(S, PHI, 1e-8, "nr_")
    om_k, pr_k, n_k = _modes(S, PHI, kt, "nr_")
    A = _cdf(om_r, 1e-4, xs, n_r)
    B = _cdf(om_k, np.sqrt(kt), xs, n_k)
    diff = B.mean(0) - A.mean(0)
    se = np.sqrt(A.var(0, ddof=1) / len(A) + B.var(0, ddof=1) / len(B))
    tol = 3 * se + 1.0 / n_r[0]
    w2min = min(o[p <= 0.5].min() for o, p in zip(om_r, pr_r))
    window = xs < w2min / np.sqrt(kt)
    full_ok = bool(np.all(np.abs(diff) <= tol))
    if window.sum() < 3:
        # the rotational band starts above the bottom of Region II (omega_II,min shrinks as
        # 1/L): there is no window below the translational band, only the full one
        print(f"C3 k_T/k_N={kt:g}: no window below omega_II,min (omega_II,min/omega_R = "
              f"{w2min / np.sqrt(kt):.3g}); max |dC| on 0.1..2 {np.abs(diff).max():.4f} "
              f"(tol {tol.max():.4f})")
        record_claim("C3", measured={f"max |dC| on 0.1..2 (k_T/k_N={kt:g})":
                                     float(np.abs(diff).max()),
                                     f"omega_II,min/omega_R (k_T/k_N={kt:g})":
                                         float(w2min / np.sqrt(kt))},
                     tolerance=f"3 seed standard errors + 1/3N = {tol.max():.4f}",
                     verdict="reproduced" if full_ok else "not reproduced",
                     figures=["fig_3_6"],
                     note=f"Region II starts at omega/omega_R = {w2min / np.sqrt(kt):.2g} "
                          "at this N: no window below it",
                     headline=f"k_T/k_N = {kt:g}: max |dC| = {np.abs(diff).max():.4f} of 3N "
                              f"modes on 0.1 < omega/omega_R < 2 (tolerance {tol.max():.4f}); "
                              f"Region II starts at omega/omega_R = {w2min / np.sqrt(kt):.2g}",
                     thesis="collapse for 0.1 < omega/omega_R < 2, k_T/k_N <= 1e-2 (Fig. 3.6)",
                     scale=scale, N=N, samples=len(A))
        assert full_ok, (f"k_T/k_N={kt:g}: max |C - C_ref| = {np.abs(diff).max():.4f} > tol "
                         f"on 0.1 < omega/omega_R < 2, and no window below Region II")
        return
    bad = window & (np.abs(diff) > tol)
    worst = int(np.argmax(np.where(window, np.abs(diff) - tol, -np.inf)))
    print(f"C3 k_T/k_N={kt:g}: tested up to omega/omega_R = {xs[window].max():.3g}; "
          f"max |dC| there {np.abs(diff[window]).max():.4f}, over the full window "
          f"{np.abs(diff).max():.4f} (tol {tol.max():.4f})")
    record_claim("C3", measured={f"max |dC| up to omega/omega_R={xs[window].max():.3g} (k_T/k_N={kt:g})":
                                 float(np.abs(diff[window]).max()),
                                 f"max |dC| on 0.1..2 (k_T/k_N={kt:g})": float(np.abs(diff).max())},
                 tolerance=f"3 seed standard errors + 1/3N = {tol.max():.4f}",
                 verdict="reproduced" if full_ok else "partly reproduced",
                 figures=["fig_3_6"],
                 note="" if full_ok else "collapse holds only below the translational band at this N",
                 headline=f"k_T/k_N = {kt:g}: max |dC| = {np.abs(diff).max():.4f} of 3N modes on "
                          f"0.1 < omega/omega_R < 2 (tolerance {tol.max():.4f}); "
                          f"{np.abs(diff[window]).max():.4f} below omega/omega_R = "
                          f"{xs[window].max():.3g} (bottom of Region II)",
                 thesis="collapse for 0.1 < omega/omega_R < 2, k_T/k_N <= 1e-2 (Fig. 3.6)",
                 scale=scale, N=N, samples=len(A))
    assert not bad.any(), (
        f"k_T/k_N={kt:g}: |C - C_ref| = {abs(diff[worst]):.4f} > tol {tol[worst]:.4f} at "
        f"omega/omega_R = {xs[worst]:.3g}")


def _regions(S, kt, prefix="nr_"):
    om, pr, _ = _modes(S, PHI, kt, prefix)
    om, pr = np.concatenate(om), np.concatenate(pr)
    return om[pr > 0.5], om[pr <= 0.5], pr


def test_C4_gap_overlap_merge(S, N, scale):
    """C4: Region I and II separated by a gap at k_T/k_N = 1e-8, overlapping at 1e-2, merged at
    >= 1 (rattler dof removed).  Gap = min omega(II) / max omega(I) > 1; merged = most modes
    mixed (0.2 < psi^R < 0.8).  Measured at N = 128: k_T/k_N = 1e-4 still shows a gap (the
    lowest translational mode scales as 1/L, at N = 1024 it falls below the top of Region I;
    the thesis's 'overlap from 1e-6' is not resolved at this N) — asserted as measured below."""
    r1, t1, _ = _regions(S, 1e-8)
    gap8 = t1.min() / r1.max()
    assert gap8 > 10, f"k_T/k_N=1e-8: min omega_II/max omega_I = {gap8:.3g} (expected a gap)"
    r2, t2, _ = _regions(S, 1e-2)
    ov = t2.min() / r2.max()
    assert ov < 1, f"k_T/k_N=1e-2: min omega_II/max omega_I = {ov:.3g} (expected overlap)"
    r4, t4, _ = _regions(S, 1e-4)
    g4 = t4.min() / r4.max()
    # Region I scales with omega_R, Region II does not: the ratio shrinks by ~ (1e-4/1e-8)^1/2
    assert g4 < gap8 / 30, f"gap ratio at 1e-4 = {g4:.3g} vs 1e-8 = {gap8:.3g}"
    print(f"C4 measured (N={N}): gap ratio 1e-8: {gap8:.3g}, 1e-4: {g4:.3g}, 1e-2: {ov:.3g}")
    record_claim("C4", measured={"gap ratio 1e-8": float(gap8), "gap ratio 1e-4": float(g4),
                                 "gap ratio 1e-2": float(ov)},
                 tolerance="gap: ratio > 10 at 1e-8; overlap: ratio < 1 at 1e-2; merged: > 50% mixed",
                 verdict="partly reproduced" if g4 > 1 else "reproduced", figures=["fig_3_2", "fig_3_4"],
                 note=f"at N={N} k_T/k_N=1e-4 still shows a gap (finite size)" if g4 > 1 else "",
                 headline=f"min omega_II / max omega_I = {gap8:.3g} (1e-8), {g4:.3g} (1e-4), "
                          f"{ov:.3g} (1e-2); > 1 is a gap",
                 thesis="gap for k_T/k_N <= 1e-8, overlap for 1e-6..1e-2, merged >= 1",
                 scale=scale, N=N, samples=len(ch3_data.params(scale)["seeds"]))
    # Region I/II split of Sec. 3.4.2: omega_c t0 = 1e-2 for phi = 0.90, k_T/k_N = 1e-8
    record_claim("C4", measured={"max omega_I (1e-8)": float(r1.max()),
                                 "min omega_II (1e-8)": float(t1.min())},
                 tolerance="omega_c inside the gap: max omega_I < 1e-2 < min omega_II",
                 verdict="reproduced" if r1.max() < 1e-2 < t1.min() else "not reproduced",
                 headline=f"gap at k_T/k_N = 1e-8: max omega_I t0 = {r1.max():.2e}, min omega_II "
                          f"t0 = {t1.min():.2e} (omega_c = 1e-2 "
                          f"{'inside' if r1.max() < 1e-2 < t1.min() else 'outside'} the gap)",
                 thesis="Regions I/II split at omega_c t0 = 1e-2 (phi = 0.90, k_T/k_N = 1e-8; "
                        "Sec. 3.4.2)", scale=scale, N=N,
                 samples=len(ch3_data.params(scale)["seeds"]), figures=["fig_3_5"])
    for kt in (1.0, 10.0):
        _, _, pr = _regions(S, kt)
        mixed = np.mean((pr > 0.2) & (pr < 0.8))
        assert mixed > 0.5, f"k_T/k_N={kt:g}: mixed fraction {mixed:.3f} (expected merged)"
    _, _, pr = _regions(S, 1e-8)
    assert np.mean((pr > 0.2) & (pr < 0.8)) < 0.01


def test_C5_participation_low_and_high(S, N, scale):
    """C5: psi^R ~ 1 at low omega and psi^T ~ 1 at high omega for k_T/k_N < 1e-4 (here 1e-8):
    every occupied bin below omega_c t0 = 1e-2 has psi^R > 0.99 and every one above has
    psi^T > 0.99 (k_T/k_N = 1e-8 couples rotation and translation at relative order
    omega_R^2/omega_II^2 ~ 1e-5).  Read on the backbone spectrum (rattlers removed with their
    contacts); the reading of all modes, where a rattler's single-grain translational mode can
    fall below omega_c (N = 1024: omega t0 ~ 1e-3, p_n = 1/N), is recorded beside it."""
    c, pr = ch3.binned(S, PHI, 1e-8, "psi_r", "nr_")
    _, pt = ch3.binned(S, PHI, 1e-8, "psi_t", "nr_")
    occ = (pr + pt) > 0
    lo, hi = occ & (c < 1e-2), occ & (c >= 1e-2)
    assert lo.any() and hi.any()
    _, pr_a = ch3.binned(S, PHI, 1e-8, "psi_r")
    _, pt_a = ch3.binned(S, PHI, 1e-8, "psi_t")
    lo_a = ((pr_a + pt_a) > 0) & (c < 1e-2)
    record_claim("C5", measured={"min psi^R below omega_c": float(pr[lo].min()),
                                 "min psi^T above omega_c": float(pt[hi].min()),
                                 "min psi^R below omega_c, all modes": float(pr_a[lo_a].min())},
                 tolerance="> 0.99 in every occupied bin (coupling ~ omega_R^2/omega_II^2 ~ 1e-5)",
                 verdict="reproduced" if pr[lo].min() > 0.99 and pt[hi].min() > 0.99
                 else "not reproduced", figures=["fig_3_5"],
                 headline=f"k_T/k_N = 1e-8, backbone: psi^R >= 1 - {1 - pr[lo].min():.1e} below "
                          f"omega t0 = 1e-2, psi^T >= 1 - {1 - pt[hi].min():.1e} above; all "
                          f"modes: min psi^R below 1e-2 = {pr_a[lo_a].min():.2f}",
                 thesis="psi^R ~ 1 at low omega, psi^T ~ 1 at high omega (Fig. 3.4)",
                 scale=scale, N=N, samples=len(ch3_data.params(scale)["seeds"]))
    assert pr[lo].min() > 0.99, f"min psi^R below omega_c: {pr[lo].min():.4f}"
    assert pt[hi].min() > 0.99, f"min psi^T above omega_c: {pt[hi].min():.4f}"


@pytest.mark.parametrize("kt", [1e-4, 1e-2])
def test_C6_region_II_independent_of_kt(S, kt, N, scale):
    """C6: the Region II DOS (psi^T > 1/2 modes) hardly depends on k_T/k_N <= 1e-2.  Cumulative
    count per 3N on omega in [1e-2, 10] compared with k_T/k_N = 1e-8; tolerance 3 seed standard
    errors + one mode.  (Same packings at both k_T, so the difference is k_T's alone.)"""
    ys = np.geomspace(1e-2, 10, 25)

    def cdf(kt_):
        om, pr, n = _modes(S, PHI, kt_)
        return np.array([[np.sum((o[p <= 0.5] <= y) & (o[p <= 0.5] > 1e-2)) / nn for y in ys]
                         for o, p, nn in zip(om, pr, n)]), n[0]
    A, n = cdf(1e-8)
    B, _ = cdf(kt)
    diff = B.mean(0) - A.mean(0)
    se = np.sqrt(A.var(0, ddof=1) / len(A) + B.var(0, ddof=1) / len(B))
    tol = 3 * se + 1.0 / n
    k = int(np.argmax(np.abs(diff) - tol))
    within = bool(np.all(np.abs(diff) <= tol))
    # 'almost independent' at 1e-2: the largest shift of the cumulative count stays below 5% of
    # the modes (a physical bound: k_T/k_N = 1e-2 adds tangential springs 1% of k_N)
    almost = bool(np.abs(diff).max() < 0.05)
    record_claim("C6", measured={f"max |dC| (k_T/k_N={kt:g})": float(np.abs(diff).max())},
                 tolerance=f"3 seed standard errors + 1/3N = {tol.max():.4f}"
                           + ("" if kt != 1e-2 else "; at 1e-2 a 5% bound"),
                 verdict="reproduced" if within else ("partly reproduced" if almost
                                                      else "not reproduced"),
                 figures=["fig_3_2"],
                 note="" if within else ("shift exceeds the sample spread; passes only a 5% bound"
                                         if almost else "shift exceeds the 5% bound"),
                 headline=f"k_T/k_N = {kt:g} vs 1e-8: max shift of the Region II cumulative count "
                          f"{np.abs(diff).max():.4f} of 3N modes (sample tolerance {tol.max():.4f})",
                 thesis="Region II almost independent of k_T/k_N <= 1e-2 (Sec. 3.4.1)",
                 scale=scale, N=N, samples=len(A))
    # measured: at 1e-2 the translational modes stiffen (lowest one 0.034 -> 0.054 at N = 128)
    assert within or kt == 1e-2, (
        f"k_T/k_N={kt:g}: |dC| = {abs(diff[k]):.4f} > {tol[k]:.4f} at omega = {ys[k]:.3g}")
    if kt == 1e-2:
        print(f"C6 at 1e-2: max |dC| = {np.abs(diff).max():.4f} (tol from spread "
              f"{tol[k]:.4f}): almost, not exactly, independent")
        assert almost, f"max |dC| = {np.abs(diff).max():.4f} at 1e-2"


@pytest.mark.parametrize("kt", [1e-8, 1e-4, 1.0, 10.0])
def test_C11_D_versus_D_H(S, kt, N, scale):
    """C11 (Fig. 3.8): D ~ D_H for k_T/k_N <= 1e-4, different for >= 1.  With xi_T = 0 (friction
    switched on from the frictionless FB state, SPEC §2) the effective Hessian with contact
    stiffnesses equals J exactly (SPEC §3): its eigenvalues agree to round-off at every k_T,
    so it cannot show the difference of Fig. 3.8(c, d).  The literal-constant reading (k_N, k_T)
    differs at every k_T, already in Region II (median frequency ratio printed).  Neither reading
    reproduces C11 as stated; asserted as measured."""
    for (phi, k, s), r in S.items():
        if phi != PHI or k != kt:
            continue
        lam_scale = np.abs(r["lam"]).max()
        dl = np.abs(np.sort(r["hc_lam"]) - np.sort(r["lam"])).max()
        assert dl <= 1e-12 * lam_scale, f"contact reading: max |lam_H - lam| = {dl:.2e}"
    om, _, _ = _modes(S, PHI, kt)
    oh, _ = ch3.pooled(S, PHI, kt, "omega", "hl_")
    ratio = np.median(np.concatenate(oh)) / np.median(np.concatenate(om))
    # literal k_N = 1 vs contact (3/2) xi_N^{1/2} ~ 0.15-0.25: Region II stiffer by ~2x in omega
    assert ratio > 1.5, f"literal reading median omega ratio {ratio:.3f}"
    print(f"C11 k_T/k_N={kt:g}: D_H(contact) == D; D_H(literal) median omega ratio {ratio:.3f}")
    record_claim("C11", measured={f"median omega ratio literal/J (k_T/k_N={kt:g})": float(ratio),
                                  "contact reading vs J": "equal to round-off"},
                 tolerance="contact reading: |dlambda| <= 1e-12 max|lambda|",
                 verdict="not reproduced", figures=["fig_3_8"],
                 note="with xi_T = 0 the contact-stiffness D_H equals D at every k_T; the literal reading differs at every k_T",
                 headline=f"k_T/k_N = {kt:g}: D_H (contact stiffnesses) = D to round-off; literal "
                          f"constants: median omega x {ratio:.2f}",
                 thesis="D ~ D_H for k_T/k_N <= 1e-4, different for >= 1 (Fig. 3.8)",
                 scale=scale, N=N, samples=len(om))


def test_C13_rattler_modes_localised(scale, N):
    """C13 (App. D): rattler removal (Z_Th = 2) removes the lowest modes, and rattler modes have
    p ~ 1/N.  Rattler-dominated modes (> 90% of |R|^2 on rattler dof) are checked to have
    p_n <= 3/N (localised on at most a few grains) and to lie at or below the bottom of the
    backbone spectrum.  At quick scale the rattlers of a frictionless-prepared packing are
    mostly grains without any contact, whose modes are exact zero modes.  At the paper scale
    the packings at phi = 0.90 (Figs D.1, D.2) are checked."""
    from thesis_repro.analysis import matrices as mx
    from thesis_repro.kernel.model import thesis_hertz
    from thesis_repro.analysis.rattlers import find_rattlers
    checked, worst_p, high = 0, 0.0, []
    from thesis_repro.analysis.rigidity import unjammed_message
    top = max(ch3_data.params(scale)["phis"])
    for (seed, phi), p0 in ch3_data.packings(scale).items():
        if scale != "quick" and phi != top:
            continue                # N = 1024: the phi of Figs D.1, D.2 (dense eigenvectors)
        if unjammed_message(p0) is not None:
            continue                # below jamming every grain is a rattler: no backbone
        p = ch3.with_friction(p0)
        rat = find_rattlers(p, 2)
        if rat.count == 0:
            continue
        J = mx.jacobian(p, thesis_hertz(1e-8)).toarray()
        mo = md.eigenmodes(J, md.mass_vector(p))
        R = mo.unit_right()
        w = np.sum(np.abs(R[rat.dof_mask() == 0]) ** 2, axis=0) if False else \
            np.sum(np.abs(R[~rat.dof_mask()]) ** 2, axis=0)
        pn = md.participation_ratio(R)
        dom = w > 0.9
        backbone = np.real(mo.lam[(w < 0.1) & mo.included()])
        assert dom.sum() >= 2 * rat.count, f"seed {seed} phi {phi}: {dom.sum()} rattler modes"
        worst_p = max(worst_p, float(pn[dom].max() * p.n))
        lam_r = np.real(mo.lam[dom])
        above = lam_r[mo.included()[dom] & (lam_r > backbone.min() + 1e-12)]
        if above.size:
            high.append((seed, float(np.sqrt(above.max())), float(np.sqrt(backbone.min()))))
        checked += 1
    localised = worst_p <= 3.0
    lowest = not high
    record_claim("C13", measured={"packings with rattlers checked": checked,
                                  "max p_n of rattler modes [1/N]": worst_p,
                                  "packings with a rattler mode above the lowest backbone mode":
                                      len(high)},
                 tolerance="p_n <= 3/N; rattler modes at or below the backbone minimum",
                 verdict=("not run" if not checked else "reproduced" if localised and lowest
                          else "partly reproduced" if localised or lowest else "not reproduced"),
                 figures=["fig_D_1", "fig_D_2"],
                 note="" if lowest else (
                     "rattler modes above the lowest backbone (rotational) mode, e.g. seed "
                     f"{high[0][0]}: omega t0 = {high[0][1]:.2e} against {high[0][2]:.2e}"),
                 headline=f"{checked} packings with rattlers: rattler modes p_n <= "
                          f"{worst_p:.2f}/N; in {len(high)} of them a rattler mode lies above "
                          "the lowest backbone mode",
                 thesis="rattler modes have p ~ 1/N (Fig. D.2)", scale=scale, N=N,
                 samples=len(ch3_data.params(scale)["seeds"]))
    assert checked > 0, "no packing with rattlers at this scale"
    assert localised, f"p_n of rattler modes up to {worst_p:.2f}/N"
    assert lowest, (f"{len(high)} packings with a rattler mode above the lowest backbone "
                    f"mode, e.g. seed {high[0][0]}: omega {high[0][1]:.3e} > {high[0][2]:.3e}")
