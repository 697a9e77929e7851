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
#   Eq. 3.9), assembled by `thesis_repro.printed.printed_jacobian`;
# * `printed (t -> +xi)` — the same with ξ_T t_ij = +ξ_T (the reading that makes B.23 follow
#   from B.12);
# * `corrected` — the analytic J of `thesis_repro.matrices.jacobian`, derived from the kernel's
#   force law (its module docstring lists the derivation and every correction).
#
# The normal elements (J_N, B.25, B.27, …) are tested with the frictionless model, the
# tangential ones (J_T, B.26, B.28, …) with a model whose normal stiffness is 1e-10 k_T, so that
# neither hides below the other's round-off.  The error measure is
# max|ΔJ| / max|J_fd| over the entries of one block type; the finite-difference error bound
# (`fd.fd_error_bound`) is printed alongside.

# %%
import numpy as np

import thesis_repro as tr
from thesis_repro import fd, printed as ab
from thesis_repro import matrices as mx
from thesis_repro.cached import cached
from thesis_repro.figures import scale_from_env

SCALE = scale_from_env()
PARAMS = {"quick": dict(N=32, phi=0.86, seed=1, increment=1e-2),
          "paper": dict(N=128, phi=0.86, seed=1, increment=1e-4)}[SCALE]
H = 1e-7
print(f"scale {SCALE!r}: {PARAMS}, h = {H}")

# %%
thesis = tr.ContactModel(normal="hertz", kt=1.0)                 # projection on (Eq. 3.9)
noproj = thesis.with_(projection=False)                          # App. B's own choice (B.3)
# the FB packing is one record of the result store (computed once; loaded by later runs)
p0 = cached("appB_packing", {"scale": SCALE, "params": PARAMS, "model": thesis.with_(kt=1e-2)},
            lambda: tr.prepare(PARAMS["N"], [PARAMS["phi"]], thesis.with_(kt=1e-2),
                               seed=PARAMS["seed"], increment=PARAMS["increment"])[PARAMS["phi"]])
p0.contacts.xi[:] = 0.0


def strained(model):
    q = p0.copy()
    tr.step_strain(q, 1e-3)
    tr.relax(q, model, 1e-12, method="fire")
    return q


def stored_strained(model):
    """:func:`strained` as one record of the result store (loaded by later runs)."""
    return cached("appB_strained", {"scale": SCALE, "params": PARAMS, "model": model,
                                    "dgamma": 1e-3, "tol": 1e-12}, strained, model)


STATES = {"xi_T = 0": (p0, thesis),
          "xi_T != 0, projection on": (stored_strained(thesis), thesis),
          "xi_T != 0, projection off": (stored_strained(noproj), noproj)}
for name, (p, m) in STATES.items():
    ca = mx.contact_geometry(p, m)
    e = np.hypot(*ca.e0.T)
    xin = np.abs(np.sum(ca.xi * ca.n, axis=1))
    print(f"{name:28s}: {len(ca.r)} contacts, xi_N in [{ca.xn.min():.1e}, {ca.xn.max():.1e}], "
          f"max|xi_T| = {e.max():.1e}, max|xi_T . n| = {xin.max():.1e}")

# %% [markdown]
# ## Error per block type

# %%
def table(p, model, part):
    if part == "N":
        m = model.with_(kt=0.0)
    else:
        m = model.with_(kn=1e-10 * model.kt)
    Jf = fd.jacobian_fd(p, m, h=H)
    bound = fd.fd_error_bound(p, m, h=H) / np.abs(Jf).max()
    cands = {"printed (t literal)": ab.printed_jacobian(p, m, "literal"),
             "printed (t -> +xi)": ab.printed_jacobian(p, m, "plus"),
             "corrected": mx.jacobian(p, m)}
    errs = {k: fd.block_errors(J, Jf) for k, J in cands.items()}
    return errs, bound


results = {}
for name, (p, m) in STATES.items():
    for part in ("N", "T"):
        # one record of the result store per (state, part): loaded by later runs and `figures`
        errs, bound = cached("appB_table", {"scale": SCALE, "params": PARAMS, "state": name,
                                            "part": part, "h": H, "model": m}, table, p, m, part)
        results[(name, part)] = errs
        print(f"\n{name}, J_{part} (FD error bound {bound:.1e} of max|J|)")
        print(f"{'eq.':>6s} {'block':>6s} " + " ".join(f"{k:>20s}" for k in errs))
        for kind, eqs in (("ij", ab.OFFDIAG_EQ), ("ii", ab.DIAG_EQ)):
            for blk, (eN, eT) in eqs.items():
                ref = errs["corrected"][(kind, blk)][1]
                if ref == 0 and all(e[(kind, blk)][0] == 0 for e in errs.values()):
                    cells = ["0 (both)".rjust(20)] * len(errs)
                else:
                    scale = ref if ref > 0 else 1.0
                    cells = [f"{e[(kind, blk)][0] / scale:20.1e}" for e in errs.values()]
                print(f"{eN if part == 'N' else eT:>6s} {kind + ':' + blk:>6s} " + " ".join(cells))

# %% [markdown]
# Entries read: relative error of that element type (0 (both) = the element is zero in the FD
# Jacobian and in the formula).  Elements whose error is at the FD level (≲ 1e-8) are right;
# anything ≳ 1e-4 is a misprint or a missing term.

# %%
THRESH = 1e-6
wrong = {}
for (name, part), errs in results.items():
    for kind, eqs in (("ij", ab.OFFDIAG_EQ), ("ii", ab.DIAG_EQ)):
        for blk, (eN, eT) in eqs.items():
            eq = eN if part == "N" else eT
            d, ref = errs["printed (t literal)"][(kind, blk)]
            dp, _ = errs["printed (t -> +xi)"][(kind, blk)]
            dc, _ = errs["corrected"][(kind, blk)]
            scale = ref if ref > 0 else 1.0
            if d / scale > THRESH or dp / scale > THRESH:
                wrong.setdefault(eq, []).append((name, kind + ":" + blk, d / scale, dp / scale,
                                                 dc / scale))
worst_corrected = max(e["corrected"][k][0] / max(e["corrected"][k][1], 1e-300)
                      for e in results.values() for k in e["corrected"]
                      if e["corrected"][k][1] > 0)
print(f"corrected J: worst relative error per block type over all states: {worst_corrected:.1e}")
print("\nprinted elements that disagree with the kernel (relative error > 1e-6):")
for eq in sorted(wrong, key=lambda s: int(s.split(".")[1])):
    for name, blk, d, dp, dc in wrong[eq]:
        print(f"  {eq:5s} {blk:6s} [{name}]: literal t {d:.1e}, t -> +xi {dp:.1e}, corrected {dc:.1e}")

# %% [markdown]
# ## The corrections, in words
# (derived in `thesis_repro/matrices.py`; each is confirmed by the table above and by the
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

# %%
print("Verdict:")
print(f"  The corrected analytic J equals the kernel's finite-difference Jacobian for every block "
      f"type to {worst_corrected:.0e} relative (FD level).")
print(f"  Printed elements that do not reproduce: {', '.join(sorted(wrong, key=lambda s: int(s.split('.')[1])))}.")
print("  At xi_T = 0 only B.26's first-term sign is wrong (the SPEC erratum); all other xi_T = 0 "
      "elements are right.  With xi_T != 0 neither substitution of t_ij makes the printed history "
      "terms right: '+xi' fixes the sign of the diagonal xx/yy history terms, but the xy/yx "
      "indices, the misplaced l-column terms, the missing l-row terms and the projection terms "
      "remain.")
