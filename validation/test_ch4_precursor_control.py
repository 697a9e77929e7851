"""C16 (Fig. 4.3, App. G): no precursor of plastic events in the harmonic frictional model, with a
control showing that the same detector sees the saddle-node precursor where one exists.

Both studies come from :func:`thesis_repro.studies.appG_precursor.precursor_study` (cached under
$THESIS_REPRO_RESULTS/ch4; cold ~45 s each on 2 shared cores):

* control: frictionless Hertz (``ContactModel("hertz", kt=0)``), N = 64, seed 2, phi = 0.90,
  scanned with Delta gamma = 1e-3 to gamma = 0.05; the largest stress drop is refined decimally to
  Delta gamma_Th = 1e-10 and states are relaxed at s = gamma_c - gamma = 10^{-k/4}, 1e-9 <= s <= 1e-4;
* harmonic: the Chapter 4 quick sample (N = 128, seed 1, k_T/k_N = 1, projection), largest stress
  drop of the Delta gamma_in = 1e-4 run, same refinement and approach grid.

Saddle-node normal form: lambda_min = A s^{1/2} (1 + B s^{1/2} + O(s)), and
g = g_reg - C s^{-1/2} + ... (Refs. [107, 108] of the thesis).
"""
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import math

import numpy as np

from thesis_repro.app.report import record_claim
import pytest

import thesis_repro as tr
from thesis_repro.studies import appG_precursor as pc


@pytest.fixture(scope="module")
def hertz(scale):
    return pc.precursor_study(pc.study_specs(scale)["hertz0"])


@pytest.fixture(scope="module")
def harmonic(scale):
    return pc.precursor_study(pc.study_specs(scale)["harmonic"])


def _window(d, lo, hi):
    return (d["s"] >= lo * 0.99) & (d["s"] <= hi * 1.01)


def test_states_force_balanced_and_event_resolved(hertz, harmonic):
    for d in (hertz, harmonic):
        assert np.all(d["app_residual"] < tr.F_TH) and np.all(d["path_residual"] < tr.F_TH)
        # bracket of the refinement = Delta gamma_Th (decimal refinement, SPEC §2)
        assert abs((d["gamma_plus"] - d["gamma_minus"]) - d["dgamma_th"]) < 1e-3 * d["dgamma_th"]
        # the drop over Delta gamma_Th = 1e-10 exceeds the threshold (1/10 of the coarse drop):
        # a discontinuity, not the smooth change |g| * 1e-10
        assert d["sigma_minus"] - d["sigma_plus"] > d["sigma_drop"]


def test_C16_control_hertz_lambda_min_vanishes_as_sqrt(hertz):
    """Frictionless Hertz: lambda_min ∝ (gamma_c - gamma)^{1/2} on the approach.

    Tolerances: (i) plain power law on 1e-9 <= s <= 1e-7: the normal form's correction shifts the
    effective exponent by |B| s^{1/2} / 2 at most (B from fit (ii)), plus 3 standard errors;
    (ii) power law with the O(s^{1/2}) correction on 1e-9 <= s <= 1e-6: the gamma_c bracket
    (+-Delta gamma_Th / 2 = 5e-11) moves log s of the smallest point by <= 0.05, i.e. the slope
    over the ln(1e3) = 6.9 range of log s by <= 0.007: we allow 0.01."""
    d = hertz
    w1 = _window(d, 1e-9, 1e-7)
    f1 = pc.fit_power(d["s"][w1], d["app_lambda_min"][w1])
    w2 = _window(d, 1e-9, 1e-6)
    f2 = pc.fit_power_corrected(d["s"][w2], d["app_lambda_min"][w2])
    print(f"C16 control (Hertz kt=0, N=64): gamma_c in ({d['gamma_minus']:.11f}, "
          f"{d['gamma_plus']:.11f}]; beta (1e-9..1e-7) = {f1['beta']:.4f} +- "
          f"{f1['beta_err']:.4f}; corrected fit beta = {f2['beta']:.4f} +- {f2['beta_err']:.4f}, "
          f"B = {f2['B']:.1f}; lambda(gamma_c-) = {float(d['lambda_minus']):.3e} -> "
          f"lambda(gamma_c+) = {float(d['lambda_plus']):.3e}")
    tol1 = abs(f2["B"]) * math.sqrt(1e-7) / 2 + 3 * f1["beta_err"]
    assert abs(f1["beta"] - 0.5) <= tol1, (f1, tol1)
    assert abs(f2["beta"] - 0.5) <= 0.01, f2
    # lambda at gamma_c- (s <= 1e-10) is far below its value 1e-4 before: a sqrt law gives
    # (1e-10 / 1e-4)^{1/2} = 1e-3; we require < 1e-2 (the s^{1/2} correction B s^{1/2} ~ 1 at
    # s = 1e-4 can change the ratio by a factor ~2)
    lam_far = d["app_lambda_min"][np.argmin(np.abs(d["s"] - 1e-4))]
    assert d["lambda_minus"] / lam_far < 1e-2
    # and the eigenvalue jumps at gamma_c (new basin)
    assert d["lambda_plus"] > 100 * d["lambda_minus"]


def test_C16_control_hertz_g_singularity(hertz):
    """g - g_reg ∝ -(gamma_c - gamma)^{-1/2}: least squares g = a + b s^{-1/2} on s <= 1e-6 has
    b < 0 and describes g to 1 % of its variation (the next term of the expansion is O(1) in s^0,
    absorbed in a, then O(s^{1/2}) relative)."""
    d = hertz
    w = d["s"] <= 1.01e-6
    s, g = d["s"][w], d["app_g"][w]
    X = np.stack([np.ones_like(s), s ** -0.5], axis=1)
    c, *_ = np.linalg.lstsq(X, g, rcond=None)
    rms = np.sqrt(np.mean((g - X @ c) ** 2))
    print(f"C16 control: g = {c[0]:.4e} + ({c[1]:.3e}) s^-1/2, rms {rms:.2e}, g range "
          f"{g.min():.3e}..{g.max():.3e}")
    assert c[1] < 0
    assert rms < 0.01 * (g.max() - g.min())


def test_C16_harmonic_no_precursor(harmonic, hertz, scale):
    """Harmonic frictional model: the same fit gives beta ~ 0, lambda_min is flat up to gamma_c-
    and jumps at gamma_c; g has no s^{-1/2} singularity.

    Tolerances: the control resolves beta to +-0.01 with the same windows; we require
    |beta| < 0.01 (a precursor would give 0.5).  Flatness: lambda(gamma_c-) / lambda(s = max) >
    0.99 (a sqrt law gives (1e-10 / 1e-5)^{1/2} = 3e-3).  Jump: |lambda+ - lambda-| exceeds 100
    times the change of lambda over the whole approach.  g: the singular amplitude |b| s_min^{-1/2}
    is below 1e-4 g (the smooth change of g over the approach, |g'| ~ 10 k_N times s <= 1e-5)."""
    d = harmonic
    w1 = _window(d, 1e-9, 1e-7)
    f1 = pc.fit_power(d["s"][w1], d["app_lambda_min"][w1])
    lam = d["app_lambda_min"]
    ratio = d["lambda_minus"] / lam[0]
    jump = abs(d["lambda_plus"] - d["lambda_minus"])
    var = lam.max() - lam.min()
    w = d["s"] <= 1.01e-6
    s, g = d["s"][w], d["app_g"][w]
    X = np.stack([np.ones_like(s), s ** -0.5], axis=1)
    c, *_ = np.linalg.lstsq(X, g, rcond=None)
    sing = abs(c[1]) * s.min() ** -0.5
    print(f"C16 harmonic (N=128): gamma_c in ({d['gamma_minus']:.11f}, {d['gamma_plus']:.11f}]; "
          f"beta = {f1['beta']:.2e} +- {f1['beta_err']:.1e}; lambda(gamma_c-)/lambda(s="
          f"{d['s'][0]:.1e}) = {ratio:.8f}; jump {float(d['lambda_minus']):.6e} -> "
          f"{float(d['lambda_plus']):.6e} (approach variation {var:.2e}); g singular part at "
          f"s = {s.min():.0e}: {sing:.2e} (g = {g.mean():.5f}); contacts created "
          f"{int(d['created'])}, broken {int(d['broken'])}")
    record_claim("C16", measured={"beta (harmonic)": [f1["beta"], f1["beta_err"]],
                                  "lambda(gamma_c-)/lambda(s_max)": float(ratio),
                                  "g singular part / g": float(sing / abs(g.mean()))},
                 tolerance="|beta| < 0.01 (the Hertz control resolves beta to 0.01)",
                 verdict="reproduced" if abs(f1["beta"]) < 0.01 and ratio > 0.99
                 else "not reproduced", figures=["fig_G_3"],
                 headline=f"lambda_min ~ s^beta with beta = {f1['beta']:.1e} +- "
                          f"{f1['beta_err']:.0e} (harmonic) vs 0.5 for the frictionless Hertz "
                          "control, down to s = 1e-9",
                 thesis="no precursor in the harmonic system (App. G, Fig. G.3)",
                 scale=scale, N=pc.study_specs(scale)["harmonic"].n, samples=1)
    assert abs(f1["beta"]) < 0.01
    assert ratio > 0.99
    assert jump > 100 * var
    assert sing < 1e-4 * abs(g.mean())
    assert d["created"] + d["broken"] > 0       # C22: contacts change at the event
