# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Chapter 5 — Conclusions, checked claim by claim
#
# Sec. 5.1 of the thesis states its conclusions in two paragraphs (Chapter 3: Hertzian grains,
# linear response; Chapter 4: harmonic grains, finite strain).  Below, each conclusion is quoted
# and followed by the verdict of the claims of the validation suite that test it (SPEC §5,
# C1–C22).  **Every verdict and number printed here is read from the validation summary**
# (`<results>/_validation/summary.json`, written by `thesis-repro validate` / `reproduce` from the
# tests' outcomes and the numbers they record with `thesis_repro.app.report.record_claim`); nothing
# is typed by hand.  Where the suite has not run, or has no test for a claim yet, the claim says
# "not yet computed".

# %%
from thesis_repro.app.figures import scale_from_env
from thesis_repro.app.report import CLAIMS, describe_claim, load_summary, verdict_counts

SCALE = scale_from_env()
summary = load_summary()   # <results>/_validation/summary.json of the configured store
if summary is None:
    print("No validation summary in the result store: every claim below is "
          "'not yet computed'. Run `thesis-repro reproduce` (or `thesis-repro validate`).")
else:
    print(f"Validation summary of {summary.get('time')} at scale {summary.get('scale')!r} "
          f"(this notebook: scale {SCALE!r}); pytest exit code {summary.get('pytest_exit')}.")

SHOWN = set()


def show(*claims):
    """Print the stored verdict and numbers of each claim."""
    for c in claims:
        SHOWN.add(c)
        print(describe_claim(summary, c))
        print()


# %% [markdown]
# ## Chapter 3: Hertzian frictional grains under infinitesimal strain
#
# > "Consequently, an expression for the rigidity of amorphous solids comprising frictional
# > grains interacting with the Hertzian force under an infinitesimal strain was obtained."
#
# The expression is Eq. (3.41), G = G_A + G_NA with the eigenmode expansion of the Jacobian;
# claim C7 compares it with the simulated step-strain rigidity (Eq. 3.18), C21 checks the
# translational zero modes it relies on (App. A).

# %%
show("C7", "C21")

# %% [markdown]
# > "It was confirmed that the DOS could be divided into two regions. In the low-frequency
# > region (Region I), the rotation of the grains was dominant. These modes are characterized by
# > the frequency (k_T/k_N)^{1/2}/t_0, where t_0 := (m/k_N)^{1/2} d^{-1/4}."

# %%
show("C4", "C5", "C2", "C3")

# %% [markdown]
# > "Region I was found to merge into the high-frequency region (Region II) in case of large
# > k_T/k_N, with translational modes dominating Region II."
#
# The merging is the last part of C4 (k_T/k_N >= 1); translational dominance of Region II is
# the second half of C5; C6 states that Region II hardly depends on k_T/k_N below 1e-2.

# %%
show("C6")
print("(C4 and C5: see above)")

# %% [markdown]
# > "For a sufficiently small k_T/k_N, the DOS obtained from the eigenvalue analysis of the
# > Jacobian matrix was similar to that obtained using the Hessian matrix analysis. However, the
# > difference between the DOS obtained using the Jacobian and that using the Hessian was visible
# > for k_T >= k_N. Therefore, the eigenvalue analysis is significant for large k_T/k_N."
#
# SPEC §3 notes that the Hessian of Fig. 3.8 is the effective Hessian of App. E, whose stiffnesses
# the thesis leaves open; the chapter of Fig. 3.8 says which reading the verdict uses.

# %%
show("C11")

# %% [markdown]
# > "Moreover, the rigidity obtained by the Jacobian matrix was consistent with that obtained
# > from the simulation. Furthermore, it was confirmed that the translational modes determined
# > the rigidity."
#
# Consistency is C7 (above); its k_T/k_N dependence is C8, C9 and C12; "translational modes
# determine the rigidity" is C10 (the Region-I part of G_NA vanishes at k_T/k_N = 1e-8).

# %%
show("C8", "C9", "C12", "C10")

# %% [markdown]
# ## Chapter 4: harmonic frictional grains under finite strain
#
# > "Chapter 4 demonstrated that the eigenvalue analysis of the Hessian matrix provided precise
# > descriptions of the rigidity and stress of dispersed frictional grains wherein the contact
# > force was described by the harmonic potential, despite the existence of stress-drop events
# > such as stress avalanches."
#
# Stress: C14 (sigma_th of Eq. 4.51 against the simulated stress); rigidity in the linear regime:
# C20 (Fig. J.1); independence of the refinement threshold: C15.

# %%
show("C14", "C20", "C15")

# %% [markdown]
# > "First, the tangential contact force in this model is no longer history-dependent. This
# > resulted in the significant simplification of the theoretical analysis."
#
# Two consequences are testable: the harmonic Jacobian equals the (symmetric) Hessian (C19), and
# the normal component that the projection of Eq. (4.10) removes stays at round-off (C18, Err of
# Eq. F.1).

# %%
show("C19", "C18")

# %% [markdown]
# > "Second, in contrast to the naive expectation, the eigenvalues in the proposed model did not
# > indicate any precursors for the stress-drop events. In essence, the stress-drop events
# > occurred suddenly through the release of contact points."

# %%
show("C16", "C22", "C17")

# %% [markdown]
# > "Third, this analysis should be extended without using the data of grains' configuration."
#
# This is an outlook (a theory of the configuration), not a result; there is nothing to compute.
#
# ## Claims not quoted in Sec. 5.1
#
# The remaining claims of the validation suite support the chapters' methods (integrator
# accuracy, rattler removal):

# %%
rest = [c for c in CLAIMS if c not in SHOWN]
show(*rest)

# %%
counts = verdict_counts(summary)
print("Verdicts over C1-C22:", ", ".join(f"{v}: {n}" for v, n in counts.items()) if counts
      else "not yet computed")
