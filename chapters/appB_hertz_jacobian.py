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
# # Appendix B — The Hertzian Jacobian, element by element
#
# **Claim (App. B, Eqs. B.25–B.60).** App. B prints every element of the Jacobian
# J = −∂F̃/∂q (Eq. 3.20) for Hertzian normal contacts f_N = k_N ξ_N^{3/2} n and the Hertz-scaled
# tangential spring f_T = −k_T ξ_N^{1/2} ξ_T, including the "history" terms proportional to
# ξ_T that an effective potential would miss (App. E).  SPEC §3 warns that the printed elements
# are not all consistent (the first term of B.26 has the sign opposite to what B.44 and the zero
# mode condition A.3 require, and the sign of the ξ_T terms depends on how t_ij = −ξ_T/|ξ_T| is
# substituted).
#
# **Computation.** The force kernel is the definition of the model, so the reference is the
# finite-difference Jacobian of the kernel itself (`fd.jacobian_fd`: central differences,
# h = 1e-7, every coordinate displaced, ξ_T advanced by the kernel's own increment rule).  Against
# it we compare, per block type (rows = force component, columns = coordinate; diagonal blocks
# J_ii and off-diagonal blocks J_ij):
#
# * `printed (t literal)` — the printed elements with ξ_T t_ij = −ξ_T (t_ij as defined after
#   Eq. 3.9), assembled by `thesis_repro.analysis.printed.printed_jacobian`;
# * `printed (t -> +xi)` — the same with ξ_T t_ij = +ξ_T (the reading that makes B.23 follow
#   from B.12);
# * `corrected` — the analytic J of `thesis_repro.analysis.matrices.jacobian`, derived from the kernel's
#   force law (its module docstring lists the derivation and every correction).
#
# The normal elements (J_N, B.25, B.27, …) are tested with the frictionless model, the
# tangential ones (J_T, B.26, B.28, …) with a model whose normal stiffness is 1e-10 k_T, so that
# neither hides below the other's round-off.  The error measure is
# max|ΔJ| / max|J_fd| over the entries of one block type; the finite-difference error bound
# (`fd.fd_error_bound`) is printed alongside.

# %%
from thesis_repro.studies import appendices as aps
from thesis_repro.app.figures import scale_from_env

SCALE = scale_from_env()
print(f"scale {SCALE!r}: {aps.APPB_PARAMS[SCALE]}, h = {aps.APPB_H}")
STATES = aps.appb_states(SCALE)                 # records of the store
for name, (p, m) in STATES.items():
    c = aps.contact_summary(p, m)
    print(f"{name:28s}: {c['contacts']} contacts, xi_N in [{c['xn_min']:.1e}, {c['xn_max']:.1e}], "
          f"max|xi_T| = {c['xi_t']:.1e}, max|xi_T . n| = {c['xi_n']:.1e}")

# %% [markdown]
# The three states: force balance without tangential history (xi_T = 0, friction switched on
# after the frictionless compression), and the same packing after a step strain 1e-3, relaxed
# once with the projection of Eq. (3.9) (xi_T stays perpendicular to n) and once without it
# (App. B's own model, Eq. B.3, where xi_T . n grows).  The history terms of the printed
# elements are tested only in the last two.
#
# ## Error per block type
#
# For each state, the normal part J_N and the tangential part J_T, one table: rows are the
# printed equations with their block (ij off-diagonal, ii diagonal; x, y, l components),
# columns the three candidates.  The finite-difference error bound is printed in each header.

# %%
results = aps.appb_block_errors(SCALE, STATES)   # one record of the store per (state, part)
for (name, part), (errs, bound) in results.items():
    print(f"\n{name}, J_{part} (FD error bound {bound:.1e} of max|J|)")
    print("\n".join(aps.appb_table_lines(errs, part)))

# %% [markdown]
# Entries read: relative error of that element type (0 (both) = the element is zero in the FD
# Jacobian and in the formula).  Elements whose error is at the FD level (<~ 1e-8) are right;
# anything >~ 1e-4 is a misprint or a missing term.  The classification below uses 1e-6, two
# decades above the FD level and two below the smallest misprint.

# %%
wrong, worst_corrected = aps.appb_misprints(results)
print(f"corrected J: worst relative error per block type over all states: {worst_corrected:.1e}")
print("\nprinted elements that disagree with the kernel (relative error > 1e-6):")
for eq, hits in wrong.items():
    for name, blk, d, dp, dc in hits:
        print(f"  {eq:5s} {blk:6s} [{name}]: literal t {d:.1e}, t -> +xi {dp:.1e}, corrected {dc:.1e}")
print(f"printed elements that do not reproduce: {', '.join(wrong)}")

# %% [markdown]
# ## The corrections, in words
# (derived in `thesis_repro/analysis/matrices.py`; each is confirmed by the table above and by the
# two-disk closed-form test `tests/test_matrices.py::test_two_disk_blocks_closed_form`)
#
# * **B.26** — first term: −k_T ξ_N^{1/2} (n^y)² (printed +).  Visible already at ξ_T = 0.
# * **B.26, B.28, B.32, B.34** (history terms) — correct: +(k_T/2) ξ_N^{−1/2} ξ_T^κ n^ζ in
#   J^{κζ}_ij.  The printed "ξ_T n^κ t^ζ" has the wrong sign with t = −ξ_T/|ξ_T| taken literally,
#   and in B.28/B.32 the indices are transposed.
# * **B.26–B.36 with the projection** (Eq. 3.9, used by the kernel and the thesis's
#   simulations; App. B drops it, B.3): extra k_T ξ_N^{1/2} [n^κ (Pξ_T)^ζ + (ξ_T·n) P^{κζ}] / r.
# * **B.30, B.36 / B.48, B.54** — J^{xℓ}, J^{yℓ} have no history term at all (f_T depends on ℓ
#   only through the increment u dℓ); the printed one belongs to J^{ℓx}, J^{ℓy} with the
#   opposite sign.  B.48 also lacks the factor k_T.
# * **B.38, B.40 / B.56, B.58** — missing history term +(k_T/2) ξ_N^{−1/2} (u·ξ_T) n^ζ, and,
#   where ξ_T·n ≠ 0, +k_T ξ_N^{1/2} (ξ_T·n) u^ζ / r (without projection this is the term B.23
#   drops by assuming f_T·n = 0).
# * **B.53** — labelled J_N,ii^{yy}; it is J_N,ii^{yℓ} = 0.

# %% [markdown]
# What the two lists say: the corrected analytic J should equal the kernel's finite-difference
# Jacobian for every block type to the FD level (the worst relative error printed first), and
# the printed elements listed last are those App. B gets wrong.  The corrections above explain
# each entry; which of them already show at xi_T = 0 and which only with tangential history is
# read from the state in brackets.  Neither substitution of t_ij makes the printed history terms
# right: '+xi' fixes the sign of the diagonal xx/yy history terms, but the xy/yx indices, the
# misplaced l-column terms, the missing l-row terms and the projection terms remain.
