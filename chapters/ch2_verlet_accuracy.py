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
# # Chapter 2 — Accuracy of the velocity-Verlet scheme with velocity-dependent forces
#
# **Claim C1 (Sec. 2.4.1).** The thesis integrates the equations of motion with the velocity
# Verlet scheme of Eqs. (2.42)–(2.44), in which the force at t + dt is evaluated with the
# half-step velocity Q(t) = q̇(t) + dt f(t)/2 instead of the unknown q̇(t + dt) (Eq. 2.32).
# From Taylor expansions (Eqs. 2.28–2.41) it concludes that the scheme "has second-order and
# first-order accuracies of Δt for **q** and **q̇**, respectively" when the force depends on the
# velocity, and second order for both when it does not.  Read against its derivation, this is a
# statement about the *one-step (local) truncation error*: the update of q matches the Taylor
# series through dt² (error O(dt³)), that of q̇ through dt (error O(dt²), the dt² term of
# Eq. 2.38); with conservative forces both one-step errors are O(dt³).  The thesis does not
# state the error at a fixed final time (global error), which is what "order of accuracy"
# usually means, and which we derive and measure here.
#
# This notebook measures both errors, for q, q̇ and (for frictional contacts) the tangential
# history ξ_T, on systems with exact or converged references:
#
# | system | forces | reference |
# |---|---|---|
# | `harmonic` | 1 dof, f = −x | exact |
# | `damped` | 1 dof, f = −x − 0.5 ẋ (drag) | exact |
# | `hertz_normal` | two disks, Hertz normal force only | solve_ivp (DOP853, rtol = atol = 1e-13) |
# | `hertz_tangential` | two disks, Hertz + Hertz-scaled tangential spring k_T = k_N, projection, no dissipation | solve_ivp |
# | `hertz_dashpot` | two disks, Chapter 3 model: the above + contact dashpots η = 1 | solve_ivp |
# | `hooke_drag` | two disks, Chapter 4 model: Hooke + linear tangential spring + drag η = 1 | solve_ivp |
# | `hertz_dashpot_noproj` (paper scale) | as `hertz_dashpot`, history not projected | solve_ivp |
#
# The two-disk systems run through the package's own kernel (`thesis_repro.velocity_verlet` on
# a 2-grain packing in a box of side L = 10); the disks (d = 1 and 1/1.4) start overlapping in an
# oblique impact with spin, so the contact normal n rotates.  The reference solves the
# continuous ODE for (q, q̇, ξ_T) with a force law written independently of the kernel (checked
# equal to it in `tests/test_verlet_accuracy.py`) and, with projection,
# dξ_T/dt = v_T − (ξ_T·ṅ) n (ξ_T rotates with the contact and stays tangent; the continuum limit
# of the kernel's increment-then-project rule), without projection dξ_T/dt = v_T.
#
# *Local error*: one step from the exact state at t = 0 compared with the exact state at dt.
# The scheme's force at the start of a step is f(q(t), Q(t − dt)) (Eq. 2.33); we measure two
# conventions: **fresh** (f(q, q̇), what the integrator does at its first step) and **scheme**
# (f(q(t), Q(t − dt)) with Q(t − dt) built from the exact state at t − dt).
# *Global error*: the integrator run from t = 0 to T = 1 t0 with dt = T/n, compared at T.
# Errors are max-norms over components.  Orders are least-squares slopes on log–log over the
# asymptotic window dt ≤ 0.1/λ (λ the fastest rate of the linearised flow), excluding errors
# below 1e-13 (local) or 1e-11 (global) where round-off and the reference's accuracy take over.

# %%
import numpy as np

from thesis_repro.studies import verlet_accuracy as va
from thesis_repro.app.figures import new_figure, save_figure, scale_from_env
from thesis_repro.app.report import print_claims

SCALE = scale_from_env()
GRIDS = va.scale_grids(SCALE)
print(f"scale {SCALE!r}: {GRIDS['local_dts'].size} local steps "
      f"({GRIDS['local_dts'].max():g} … {GRIDS['local_dts'].min():g}), "
      f"{GRIDS['nsteps'].size} global step counts to T = {GRIDS['t_final']} t0, "
      f"variants: {GRIDS['variants']}")

# %% [markdown]
# ## Derivation of the orders
#
# Write a = f/M for the generalized acceleration and start a step from the exact state.
#
# **q.** q(t+dt) = q + dt q̇ + dt² a(q, q̇)/2 + O(dt³).  The scheme uses a(q, Q(t−dt)) with
# Q(t−dt) − q̇(t) = −dt a/2 + O(dt²), so the position update differs from the Taylor series by
# dt²·O(dt) = O(dt³) in both conventions: **local error of q is O(dt³)**.
#
# **q̇.** The trapezoidal rule q̇(t+dt) = q̇ + dt [a(t) + a(t+dt)]/2 + O(dt³) is exact to O(dt³).
# The scheme evaluates a(t+dt) at Q(t) = q̇(t+dt) − dt a/2 + O(dt²), so
# a(q(t+dt), Q(t)) − a(t+dt) = −(dt/2) (∂a/∂q̇) a + O(dt²), and the velocity update errs by
# −(dt²/4)(∂a/∂q̇) a ("fresh") or −(dt²/2)(∂a/∂q̇) a ("scheme": the start force errs by the
# same amount, the term of Eq. 2.38).  **Local error of q̇ is O(dt²) with velocity-dependent
# forces, O(dt³) without** (∂a/∂q̇ = 0), and the two conventions differ by a factor 2 in the
# leading coefficient — a sharp, measurable prediction.
#
# **ξ_T.** The kernel adds dq = dt Q projected on the tangent of the *new* normal n(t+dt) (and,
# with projection, removes the normal component of the old ξ_T, which shortens a rotated ξ_T by
# |ξ_T|(1 − cos δθ)).  The exact increment is ∫ v_T dt along the rotating tangent; the midpoint
# would be n(t+dt/2).  Using n(t+dt) misses it by dt·Q·(n(t+dt) − n(t+dt/2)) = O(dt²), and the
# shortening is O(δθ²) = O(dt²): **local error of ξ_T is O(dt²) whenever n rotates**, even
# without any velocity-dependent force.
#
# **Global.** After N = T/dt steps the local errors, propagated by the (bounded, Lipschitz)
# flow, add up: a *systematic* local error O(dt^{k+1}) gives a global error O(dt^k).  For the
# conservative force of q alone the local errors are O(dt³) and the scheme is the symplectic
# velocity Verlet: **global O(dt²)** for q and q̇.  With velocity-dependent forces the O(dt²)
# velocity error has a definite sign in every step (for linear drag it is the effective-mass
# shift m → m(1 − γ dt/2) of the modified equation), it does not cancel, and it feeds q through
# q̇: **global O(dt) for both q and q̇** — the position is *not* second-order accurate globally.
# The same holds for frictional contacts whose normal rotates, through ξ_T, even without
# dissipation.

# %%
results = va.chapter2_results(SCALE)   # one record of the store
print(f"measured {len(results)} systems (computed or loaded from the store)")

# %%
def fmt(f):
    return f"{f.slope:6.3f} ± {f.stderr:.3f}"


print(f"{'system':22s} {'rate':>6s} | {'local q':>15s} {'local q̇':>15s} {'local ξ':>15s} | "
      f"{'global q':>15s} {'global q̇':>15s} {'global ξ':>15s} | q̇ scheme/fresh")
for name, m in results.items():
    cells = []
    for kind in ("local", "global"):
        for v in ("q", "qdot", "xi"):
            key = (kind, v, "fresh")
            cells.append(fmt(m.fits[key]) if key in m.fits else f"{'—':>15s}")
    print(f"{name:22s} {m.rate:6.2f} | {' '.join(cells[:3])} | {' '.join(cells[3:])} | "
          f"{m.qdot_ratio:.4f}")
print("\nlocal orders with the 'scheme' first-step force (Q(t - dt) from the exact state at t - dt):")
for name, m in results.items():
    cells = [fmt(m.fits[("local", v, "scheme")]) for v in ("q", "qdot", "xi")
             if ("local", v, "scheme") in m.fits]
    print(f"  {name:22s} " + "  ".join(cells))

# %% [markdown]
# **Control for the history update.**  If the O(dt²) local error of ξ_T comes from the rotation
# of the normal, it must disappear when the normal does not rotate at the start of the step.
# A central approach with spins only (ṅ(0) = 0, `verlet_accuracy.central_impact_system`) tests
# this: the derivation predicts a local ξ_T error O(dt³) there.

# %%
ctrl, ctrl_fit = va.central_impact_control(SCALE)   # one record of the store
print(f"central impact (dn/dt(0) = 0): local order of xi_T {fmt(ctrl_fit)} (derived 3); "
      f"oblique impact: {fmt(results['hertz_tangential'].fits[('local', 'xi', 'fresh')])} (derived 2)")

# %% [markdown]
# ## Figure 2.1 — error versus time step
#
# Top row: local (one-step) errors, bottom row: global errors at T = 1 t0; columns q, q̇, ξ_T.
# Open symbols: conservative systems; filled: velocity-dependent forces.  Grey lines: slopes 1,
# 2, 3 for reference.  The CSV holds every curve, both first-step conventions included.

# %%
fig, axes = new_figure(2, 3, figsize=(10.0, 6.4), sharex="col")
markers = {"harmonic": "o", "damped": "o", "hertz_normal": "s", "hertz_tangential": "D",
           "hertz_dashpot": "^", "hooke_drag": "v", "hertz_dashpot_noproj": "<"}
colors = {name: f"C{k}" for k, name in enumerate(markers)}
for r, kind in enumerate(("local", "global")):
    for c, var in enumerate(("q", "qdot", "xi")):
        ax = axes[r, c]
        for name, m in results.items():
            curve = m.local["fresh"] if kind == "local" else m.glob
            err = getattr(curve, var).copy()
            if np.all(np.isnan(err)):
                continue
            err[err <= 0] = np.nan          # exact zeros (round-off) cannot be drawn on log axes
            filled = m.velocity_dependent
            ax.loglog(curve.dt, err, marker=markers.get(name, "x"), ms=3.5, lw=0.9,
                      color=colors.get(name, "k"), mfc=None if filled else "none", label=name)
        x = np.array([1e-5, 1e-1])
        # the three reference slopes as one curve (NaN breaks it), named once in the legend
        ref_x, ref_y = [], []
        for p, y0 in ((1, 1e-2), (2, 1e-3), (3, 1e-4)):
            ref_x += [*x, np.nan]
            ref_y += [*(y0 * (x / 0.1) ** p), np.nan]
            ax.text(1.2e-5, y0 * (1.2e-4) ** p, f"dt$^{p}$", fontsize=7, color="0.4",
                    va="bottom")
        ax.loglog(ref_x, ref_y, color="0.6", lw=0.7, ls="--", label="slopes 1, 2, 3")
        ax.set_title(f"{kind} error of {dict(q='q', qdot='q̇', xi='ξ_T')[var]}")
        ax.set_ylabel(f"max |error| [{dict(q='d, rad', qdot='d/t0, rad/t0', xi='d')[var]}]")
        if r == 1:
            ax.set_xlabel("dt [t0]")
axes[0, 0].legend(fontsize=6, loc="lower right")
paths = save_figure(fig, "fig_2_1", va.figure_columns(results),
                    {"N": 2, "samples": 1, "scale": SCALE, "systems": list(results),
                     "t_final": GRIDS["t_final"], "error_norm": "max over components",
                     "reference": "exact (1-dof); solve_ivp DOP853 rtol=atol=1e-13 (two disks)",
                     "fitted_orders": va.fitted_orders(results)},
                    caption="local (one step) and global (to t_final) error of velocity Verlet "
                            "against dt, per system")
print("written:", ", ".join(p.name for p in paths.values()))

# %% [markdown]
# ## Verdict
#
# The cell below compares every fitted order with the derived one, with the tolerance
# 3 × (standard error of the slope) + (curvature: difference of the slopes of the two halves of
# the window) + 0.05 (`verlet_accuracy.order_tolerance`), and checks the predicted factor 2
# between the leading local q̇ errors of the two first-step conventions.

# %%
bad = va.order_disagreements(results)
print("orders agreeing with the derivation:", "all" if not bad else f"all but {len(bad)}")
for b in bad:
    print("  DISAGREES:", b)
grp = va.order_groups(results)
vd, cons, hist = grp["velocity"], grp["conservative"], grp["history"]
span, agrees = va.order_span, va.orders_agree


def word(ok):
    return "agrees with the derivation" if ok else "DISAGREES with the derivation"


print(f"\nvelocity-dependent forces ({', '.join(m.name for m in vd)}):")
print(f"  local order of q {span(vd, 'local', 'q')}, of q̇ {span(vd, 'local', 'qdot')}"
      f"  -> thesis's one-step statement (q: O(dt^3), q̇: O(dt^2)): "
      f"{'reproduced' if agrees(vd, 'local', 'q') and agrees(vd, 'local', 'qdot') else 'NOT reproduced'}")
print(f"  global order of q {span(vd, 'global', 'q')}, of q̇ {span(vd, 'global', 'qdot')}"
      f"  -> derived first order for both: "
      f"{word(agrees(vd, 'global', 'q') and agrees(vd, 'global', 'qdot'))}")
print(f"  q̇ local error ratio scheme/fresh: "
      f"{', '.join(f'{m.qdot_ratio:.4f}' for m in vd)} (derived: 2)")
print(f"conservative, no history ({', '.join(m.name for m in cons)}):")
print(f"  local q {span(cons, 'local', 'q')}, q̇ {span(cons, 'local', 'qdot')}; "
      f"global q {span(cons, 'global', 'q')}, q̇ {span(cons, 'global', 'qdot')}")
print(f"elastic tangential spring, rotating normal ({', '.join(m.name for m in hist)}):")
print(f"  local q {span(hist, 'local', 'q')}, q̇ {span(hist, 'local', 'qdot')}, "
      f"ξ_T {span(hist, 'local', 'xi')}; global q {span(hist, 'global', 'q')}, "
      f"q̇ {span(hist, 'global', 'qdot')}, ξ_T {span(hist, 'global', 'xi')}")

# %% [markdown]
# **Reading.** The numbers above are the verdict; in words (valid when the cell above reports
# no disagreement):
#
# * The thesis's statement "second-order for q, first-order for q̇" is correct as a statement
#   about the **one-step (local) error**: q errs by O(dt³), q̇ by O(dt²) when forces depend on
#   the velocity (dashpots, drag), and both by O(dt³) otherwise.  The leading q̇ coefficient
#   matches −(dt²/4)(∂a/∂q̇) a for the integrator's first step and twice that for the steady
#   scheme (Eq. 2.38), as derived (see also `validation/test_ch2_verlet.py`).
# * It is **not** a statement about the **global error** at fixed time: with velocity-dependent
#   forces both q and q̇ are only **first-order** accurate; conservative forces give the usual
#   second order for both.
# * The tangential history adds a second source of first-order global error: its increment
#   uses the normal at the new position, which makes its one-step error O(dt²) whenever the
#   contact rotates (the central-impact control, whose normal does not rotate at the start,
#   has a local ξ_T error O(dt³)), so even an *elastic* frictional contact (no dissipation) is integrated to
#   first order globally (at large dt the O(dt²) contribution of the conservative part still
#   dominates, hence the curvature of that curve).  Projection or no projection of ξ_T makes
#   no difference to the orders (paper scale).
# * For the thesis's use — relaxation to a force-balanced state, where only the end point
#   matters and velocities vanish — the first-order global accuracy is harmless; for dynamics
#   it means halving dt only halves the error.
#
# The stored verdict of the validation suite's claim on the integrator (C1, from
# `validation/test_ch2_verlet.py` on the same measurements):

# %%
print_claims("C1")
