"""The methods at the extremes of their parameters.

Each case either passes its invariants or raises / warns with a message that says what went
wrong and what to change.  Invariants (the same for every case that returns a result):

* force balance: max |F~_i^alpha| < F_Th at the FB state (Sec. 2.3.2);
* translational zero modes J e_x = J e_y = 0 (App. A, C21);
* eigen residual max_n ||J R_n - lambda_n M R_n|| / (||J||_1 ||R_n||) < 1e-9;
* theory G: eigen-expansion of M^{-1} J (Eq. 3.40) = sparse direct solve of J u = b (Eq. 3.33);
* simulated G (step strain + FIRE to F_Th, Eq. 3.18) = theory G within the bound derived in
  :func:`sim_bound` (F_Th floor / Delta gamma + second-order term).

Packings (all made here, cheaply): N = 32, seed 1, one compression path from phi = 0.6 in
increments Phi = 2.5e-3 (intermediate increments relaxed to 1e-10, snapshots to F_Th = 1e-14) with
a snapshot at every 2.5e-3 from 0.80 to 0.86 and at 0.90; N = 16, seed 3, compressed to 0.90 in
increments 1e-2.  The N = 16384 case is the N = 16 packing tiled 32 x 32
(:func:`thesis_repro.studies.appX_atlas.tile_packing`): an exact FB state whose rigidity must equal the N = 16
one, so the sparse path is checked against the N = 16 eigen-expansion at no preparation cost.
"""
from __future__ import annotations

import math
import re
import resource
import tracemalloc
import warnings

import numpy as np
import pytest

import thesis_repro as tr
from thesis_repro.analysis import fd, matrices as mx
from thesis_repro.studies.appX_atlas import tile_packing
from thesis_repro.studies.ch3_spectra import with_friction
from thesis_repro.kernel.integrate import FireParams
from thesis_repro.analysis.modes import eigenmodes
from thesis_repro.protocols.prepare import F_TH, compress, random_start, residual, step_strain
from thesis_repro.analysis.rattlers import find_rattlers
from thesis_repro.analysis.rigidity import (
    UnjammedWarning, linear_response, nonaffine_direct, unjammed_message)
from thesis_repro.protocols.shear import simulated_rigidity

EPS = np.finfo(float).eps
FREE = tr.ContactModel(normal="hertz")
GRID = tuple(np.round(np.arange(0.80, 0.86 + 1e-9, 2.5e-3), 4)) + (0.90,)


def model_for(kt):
    return FREE if kt == 0 else tr.thesis_hertz(kt)


def state_for(p0, kt):
    return p0.copy() if kt == 0 else with_friction(p0)


@pytest.fixture(scope="module")
def path32():
    p = random_start(32, FREE, seed=1)
    snaps = compress(p, FREE, GRID, increment=2.5e-3, tol_intermediate=1e-10)
    return {phi: s for phi, (s, _) in snaps.items()}


@pytest.fixture(scope="module")
def fb16():
    p = random_start(16, FREE, seed=3)
    return compress(p, FREE, [0.90], increment=1e-2, tol_intermediate=1e-10)[0.90][0]


def jammed(p):
    return unjammed_message(p) is None


def keep_mask(p, J):
    """Non-rattler dof whose row or column of J is non-zero (drops l of a frictionless J)."""
    a = abs(J)
    live = (np.asarray(a.sum(axis=1)).ravel() > 0) | (np.asarray(a.sum(axis=0)).ravel() > 0)
    return find_rattlers(p, 2).dof_mask() & live


def zero_mode_error(J):
    """max(|J e_x|, |J e_y|) / max|J|."""
    n3 = J.shape[0]
    out = 0.0
    for a in (0, 1):
        e = np.zeros(n3)
        e[a::3] = 1.0
        out = max(out, np.abs(J @ e).max())
    return out / abs(J).max()


def sim_bound(p, model, J, keep, b, s, G, dgamma):
    """Bound on |G_sim - G_theory| for a step dgamma relaxed to F_Th.

    Both FB states (before and after the step) carry residual forces r0, r1 with
    |r|_inf < F_Th.  To linear order their positions differ from the exact FB states by
    J^+ r, so sigma differs by s . J^+ r = w . r with J^T w = s on the kept dof:
    |Delta G| <= ||w||_2 ||r1 - r0||_2 / dgamma <= 2 sqrt(3N) F_Th ||w||_2 / dgamma.
    The second-order term (1/2) G' dgamma has G' ~ G / xi_N ~ 1e2 G for the overlaps
    xi_N ~ 1e-2 at phi = 0.90; with a factor 10 margin: 1e3 |G| dgamma.
    """
    w = nonaffine_direct(J.T, s, b, keep=keep).u
    return 2 * math.sqrt(3 * p.n) * F_TH * np.linalg.norm(w) / dgamma + 1e3 * abs(G) * dgamma


def check_invariants(p, model, *, simulate=True, dgamma=1e-6, fire_params=None, eigen=True):
    """Assert every invariant of the module docstring; return the measured numbers."""
    res = residual(p, model)
    assert res < F_TH, f"not force balanced: residual {res:.3e} >= F_Th"
    J = mx.jacobian(p, model)
    assert np.all(np.isfinite(J.data))
    # J e_x is a sum of <= 2 x 8 entries per row, each <= max|J|: round-off <= 16 eps max|J|,
    # margin 4
    zm = zero_mode_error(J)
    assert zm <= 64 * EPS, f"J e_x, J e_y = {zm:.3e} max|J|"
    keep = keep_mask(p, J)
    out = {"residual": res, "zero_mode": zm}
    lr = linear_response(p, model, keep=keep, eigen=False, thesis=False)
    out["G_direct"] = G = lr["G_direct"]
    if eigen:
        md = eigenmodes(J.toarray(), p.gmass.ravel())
        assert md.residual < 1e-9, f"eigen residual {md.residual:.3e}"
        from thesis_repro.analysis.rigidity import nonaffine_eigen
        d = tr.analysis.rigidity.derivatives(p, model, normal_part=False)
        er = nonaffine_eigen(d["J"], d["b"], d["s"], mass=p.gmass.ravel(), modes=md)
        out["G_eigen"] = Ge = d["GA"] + er.G_NA
        out["eig_residual"] = md.residual
        # both are exact linear algebra on the same J: they differ by eps cond(J) (~1e-12 here)
        # and by the modes below the zero-mode threshold lambda <= 1e-12, which the direct
        # solve keeps; their share of G is O(k_T/k_N) (b^l, s^l and lambda all scale with
        # k_T), negligible for the k_T/k_N <= 1e-10 where such modes exist.  rtol 1e-8.
        assert abs(Ge - G) <= 1e-8 * abs(G), f"G eigen {Ge!r} != G direct {G!r}"
    if simulate:
        d = tr.analysis.rigidity.derivatives(p, model, normal_part=False)
        sim = simulated_rigidity(p, model, dgamma, fire_params=fire_params)
        bound = sim_bound(p, model, d["J"], keep, d["b"], d["s"], G, dgamma)
        out.update(G_sim=sim.G, sim_bound=bound, sim_iterations=sim.iterations)
        assert abs(sim.G - G) <= bound, (f"G_sim {sim.G!r} vs theory {G!r}: "
                                         f"|diff| {abs(sim.G - G):.3e} > bound {bound:.3e}")
    return out


# ------------------------------------------------------------------------------------ k_T/k_N
@pytest.mark.parametrize("kt", [0.0, 1e-12, 1e-10, 10.0])
def test_kt_extremes_pass_invariants(path32, kt):
    """k_T/k_N = 0 (frictionless, 2N dof), 1e-12, 1e-10 (rotational eigenvalues at or below the
    1e-12 zero-mode threshold), 10 (thesis's largest): all invariants hold at phi = 0.90."""
    p0 = path32[0.90]
    out = check_invariants(state_for(p0, kt), model_for(kt))
    print(f"kt={kt}: {out}")


def test_kt_100_fire_diverges_with_clear_message_and_fix_works(path32):
    """k_T/k_N = 100: FIRE with the thesis's dt_max = 0.1 t0 is above the explicit stability
    limit of the tangential springs and diverges; the error says so and names the fix
    (a smaller FireParams.dt_max), with which every invariant holds."""
    p = state_for(path32[0.90], 100.0)
    m = model_for(100.0)
    with pytest.raises(FloatingPointError, match=r"dt_max.*FireParams\(dt_max"):
        simulated_rigidity(p, m, 1e-6)
    out = check_invariants(p, m, fire_params=FireParams(dt_max=0.05))
    print(f"kt=100: {out}")


# ------------------------------------------------------------------------------------- phi
def test_path_crosses_jamming(path32):
    """The N = 32 path starts unjammed at 0.80 and is jammed at 0.90 (phi_J of the 50:50, 1.4
    mixture ~ 0.84, with a sample spread of a few 1e-2 at N = 32)."""
    assert not jammed(path32[0.80])
    assert jammed(path32[0.90])


def lowest_jammed(path32):
    phis = sorted(path32)
    for k, phi in enumerate(phis):
        if jammed(path32[phi]):
            return phis[k - 1], phi
    raise AssertionError("never jammed")


@pytest.mark.parametrize("kt", [1e-4, 1.0])
def test_lowest_jammed_phi_passes_invariants(path32, kt):
    """At the first jammed snapshot of the path (marginal: rattlers, smallest overlaps), the
    linear response on the rattler-free dof passes its invariants.  Without removing the
    rattlers the direct solve is singular and says to remove them."""
    _, phi_j = lowest_jammed(path32)
    p = state_for(path32[phi_j], kt)
    m = model_for(kt)
    out = check_invariants(p, m, simulate=False)
    n_rat = int(find_rattlers(p, 2).rattler.sum())
    if n_rat:
        # rattlers that still touch a grain leave floppy modes in the default keep
        try:
            linear_response(p, m, eigen=False, thesis=False)
        except ValueError as exc:
            assert "rattler" in str(exc)
    print(f"phi_J={phi_j} kt={kt} rattlers={n_rat}: {out}")


@pytest.mark.parametrize("kt", [0.0, 1e-4])
def test_just_below_jamming_raises_or_warns(path32, kt):
    """Just below the first jammed snapshot every grain is a rattler: linear_response raises a
    ValueError saying the packing is not jammed and to compress further; the simulated G
    (relaxation noise) comes with an UnjammedWarning."""
    phi_u, _ = lowest_jammed(path32)
    p = state_for(path32[phi_u], kt)
    m = model_for(kt)
    with pytest.raises(ValueError, match=r"not jammed.*Compress to a higher phi"):
        linear_response(p, m)
    with pytest.warns(UnjammedWarning, match="not jammed"):
        sim = simulated_rigidity(p, m, 1e-6)
    print(f"phi={phi_u} kt={kt}: G_sim = {sim.G:.3e} (noise)")


def test_phi_083(path32):
    """phi = 0.83 (the thesis's lowest): jammed on this path -> invariants; unjammed -> the
    clear error of the previous test (both outcomes are checked, whichever this path gives)."""
    p = state_for(path32[0.83], 1e-4)
    m = model_for(1e-4)
    if jammed(p):
        print(check_invariants(p, m, simulate=False))
    else:
        with pytest.raises(ValueError, match="not jammed"):
            linear_response(p, m)


# ---------------------------------------------------------------------------------------- N
def test_N2_box_too_small_says_what_to_change():
    """N = 2 at phi = 0.6: L = 1.41 d < 2 d_max, the minimum-image convention fails; the error
    names the box side and what to change."""
    for make in (lambda: tr.new_packing(2, 0.6, seed=1),
                 lambda: random_start(2, FREE, seed=1)):
        with pytest.raises(ValueError, match=r"too small.*use more grains or a lower phi"):
            make().ensure_contacts()


@pytest.mark.parametrize("kt", [1e-4, 1.0])
def test_N16_passes_invariants(fb16, kt):
    out = check_invariants(state_for(fb16, kt), model_for(kt))
    print(f"N=16 kt={kt}: {out}")


def test_N16384_sparse_path_within_memory(fb16):
    """N = 16384 (the N = 16 FB packing tiled 32 x 32): Jacobian assembly and the sparse solve
    of the rigidity stay far below the 4 GiB target; G equals the N = 16 value (eigen-expansion
    and direct solve) because the tiled response is the periodic repetition of the original.

    Memory: tracemalloc sees numpy/Python allocations (not SuperLU's C heap), the resident-set
    high-water mark bounds everything; both are asserted below 4 GiB."""
    kt = 1e-4
    m = model_for(kt)
    small = state_for(fb16, kt)
    ref = linear_response(small, m, keep=keep_mask(small, mx.jacobian(small, m)), thesis=False)
    big = with_friction(tile_packing(fb16, 32))
    assert big.n == 16384
    # the tile's coordinates are shifted by up to L' = 104 d: their rounding (eps L') moves
    # forces by <= max|J| eps L' per neighbour (<= 8): residual <= F_Th + 8 eps L' max|J|
    res = residual(big, m)
    assert res <= F_TH + 8 * EPS * big.L * 1.0, res
    tracemalloc.start()
    try:
        J = mx.jacobian(big, m)
        assert J.shape == (3 * 16384, 3 * 16384)
        zm = zero_mode_error(J)
        lr = linear_response(big, m, keep=keep_mask(big, J), eigen=False, thesis=False)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # Linux: KiB
    print(f"N=16384: tracemalloc peak {peak / 2**20:.1f} MiB, max RSS {rss / 2**20:.0f} MiB, "
          f"G {lr['G_direct']!r} vs N=16 {ref['G_direct']!r} / {ref['G_eigen']!r}, "
          f"residual {lr['residual_direct']:.2e}")
    assert zm <= 64 * EPS
    assert peak < 4 * 2**30 and rss < 4 * 2**30
    # same linear algebra on a 1024x larger matrix of the same condition number: rtol 1e-8
    assert abs(lr["G_direct"] - ref["G_direct"]) <= 1e-8 * abs(ref["G_direct"])
    assert abs(lr["G_direct"] - ref["G_eigen"]) <= 1e-8 * abs(ref["G_eigen"])


# -------------------------------------------------------------------------------- Delta gamma
def test_dgamma_1e10_within_F_Th_floor(path32):
    """Delta gamma = 1e-10: the finite difference is dominated by the F_Th floor
    (|Delta G| <= 2 sqrt(3N) F_Th ||w|| / Delta gamma, :func:`sim_bound`); the simulated G still
    agrees with theory within that bound, and the affine stress change alone agrees with the
    analytic G_A within the round-off of sigma (eps sum |f^x r^y| / L^2 per evaluation)."""
    kt = 1e-4
    p = state_for(path32[0.90], kt)
    m = model_for(kt)
    out = check_invariants(p, m, dgamma=1e-10, eigen=False)
    sim = simulated_rigidity(p, m, 1e-10)
    ca = mx.contact_geometry(p, m)
    sig_abs = np.sum(np.abs(ca.f[:, 0] * ca.ry)) / p.L ** 2
    GA = mx.affine_rigidity(p, m)
    # two evaluations, each summing P terms: <= 2 P eps sig_abs, over Delta gamma
    tol_a = 2 * len(ca.r) * EPS * sig_abs / 1e-10 + 1e3 * abs(GA) * 1e-10
    assert abs(sim.G_A_step - GA) <= tol_a, (sim.G_A_step, GA, tol_a)
    print(f"dgamma=1e-10: {out}; G_A step {sim.G_A_step!r} vs {GA!r} (tol {tol_a:.1e})")


# ----------------------------------------------------------------------- vanishing overlaps
def two_disks(xn, angle=0.7, L=6.0, xi=(2e-3, 1e-3)):
    diam = np.array([1.0, 1.0 / 1.4])
    r = 0.5 * diam.sum() - xn
    nvec = np.array([math.cos(angle), math.sin(angle)])
    q = np.zeros((2, 3))
    q[0, :2] = [0.5, 0.5]       # near the origin: coordinates carry ~1e-16 absolute rounding
    q[1, :2] = q[0, :2] - r * nvec
    mass = diam ** 2
    p = tr.Packing(q, np.zeros((2, 3)), diam, mass, mass * diam ** 2 / 8, L, 0.0,
                   tr.kernel.neighbors.Contacts(0.3))
    p.ensure_contacts()
    u = np.array([nvec[1], -nvec[0]])
    p.contacts.xi[0] = np.dot(xi, u) * u      # tangent history (the projection keeps it)
    p.contacts.touch[0] = 1
    return p


@pytest.mark.parametrize("xn", [1e-4, 1e-6, 1e-8, 1e-10])
def test_hertz_jacobian_small_overlap_matches_fd(xn):
    """Overlaps xi_N -> 0, where the Hertz history term (k_T/2) xi_N^{-1/2} xi_T grows: J still
    equals the central differences of the kernel taken with h = xi_N / 100 (no pair opens
    within +-h), within fd.fd_error_bound."""
    m = tr.thesis_hertz(1.0)
    p = two_disks(xn)
    J = mx.jacobian(p, m).toarray()
    h = xn / 100
    with warnings.catch_warnings():
        warnings.simplefilter("error")           # a pair opening within 4 h would warn
        Jf = fd.jacobian_fd(p, m, h=h)
    err = np.abs(J - Jf).max()
    bound = fd.fd_error_bound(p, m, h=h)
    print(f"xn={xn}: max|J - FD| = {err:.3e}, bound {bound:.3e}, max|J| = {np.abs(J).max():.3e}")
    assert err <= bound
    assert zero_mode_error(mx.jacobian(p, m)) <= 64 * EPS


@pytest.mark.parametrize("xn", [1e-13, 1e-15, 3e-17])
def test_hertz_jacobian_unresolved_overlap_is_finite(xn):
    """Below the FD-resolvable range J stays finite with its zero modes, and the history
    factor is capped at k_T / (2 xn_floor^{1/2}) (matrices module doc)."""
    m = tr.thesis_hertz(1.0)
    p = two_disks(xn)
    ca = mx.contact_geometry(p, m)
    J = mx.jacobian(p, m)
    assert np.all(np.isfinite(J.data))
    if len(ca.r):
        floor = mx.default_xn_floor(p)
        assert ca.ch[0] <= 0.5 * m.kt / math.sqrt(floor) * (1 + 1e-12)
        assert zero_mode_error(J) <= 64 * EPS


def test_marginal_packing_with_history_passes_invariants(path32):
    """The smallest overlaps of a force-balanced packing: the first jammed snapshot, sheared by
    1e-4 and relaxed (so xi_T != 0 and the xi_N^{-1/2} history terms act) — invariants hold."""
    _, phi_j = lowest_jammed(path32)
    m = model_for(1.0)
    p = state_for(path32[phi_j], 1.0)
    step_strain(p, 1e-4)
    tr.fire(p, m, F_TH, raise_on_failure=True)
    if not jammed(p):
        pytest.fail("the marginal packing unjammed under a 1e-4 strain step: choose another")
    ca = mx.contact_geometry(p, m)
    out = check_invariants(p, m, simulate=False)
    print(f"phi_J={phi_j}: min xi_N {ca.xn.min():.3e}, max |xi_T| "
          f"{np.hypot(*ca.xi.T).max():.3e}: {out}")


# ------------------------------------------------------------- jammed or not
@pytest.fixture(scope="module", params=[(16, 3), (64, 0)], ids=["N16", "N64"])
def below_above(request):
    """One compression path per N (increments 1e-2 relaxed to 1e-10, snapshots to F_Th) with
    snapshots at phi = 0.80 (below jamming: phi_J ~ 0.84 for this mixture; at N = 16 / 64 the
    snapshot has no or only residual contacts, xi_N <~ 1e-9) and 0.90 (jammed)."""
    n, seed = request.param
    snaps = compress(random_start(n, FREE, seed=seed), FREE, [0.80, 0.90], increment=1e-2,
                     tol_intermediate=1e-10)
    return n, snaps[0.80][0], snaps[0.90][0]


def xy_dof(n):
    return np.tile([True, True, False], n)


def test_below_jamming_is_reported_with_counts_and_fix(below_above):
    """phi = 0.80: jamming_check says 'not jammed', gives Z found vs Z_iso needed and says to
    compress further; linear_response raises that message (frictionless and k_T/k_N = 1);
    modes.spectrum with expected_zero_modes = 2 warns with the number of extra zero modes."""
    n, p80, _ = below_above
    for model in (FREE, tr.thesis_hertz(1.0)):
        p = state_for(p80, model.kt)
        chk = tr.analysis.rigidity.jamming_check(p, model)
        assert not chk.jammed
        assert re.search(r"not jammed.*Z = .* vs Z_iso = .* needed.*Compress to a higher phi",
                         chk.message), chk.message
        with pytest.raises(ValueError, match=r"not jammed.*Compress to a higher phi"):
            linear_response(p, model)
    J = mx.jacobian(p80, FREE)
    npairs = len(mx.contact_geometry(p80, FREE).i)
    with pytest.warns(tr.analysis.modes.UnjammedWarning, match=r"not jammed: M\^-1 J has (\d+) zero") as w:
        tr.analysis.modes.spectrum(J, p80.gmass.ravel(), keep=xy_dof(n), expected_zero_modes=2)
    extra = int(re.search(r"has (\d+) zero", str(w[0].message)).group(1))
    # each frictionless contact adds a 2x2 block (k n n^T + (f/r) P) to J: rank J <= 2 P, so
    # at least 2N - 2P modes vanish, 2 of which are the translations
    assert extra >= 2 * n - 2 * npairs - 2, (extra, npairs)
    print(f"N={n} phi=0.80: {npairs} touching pairs, {extra} extra zero modes; {chk.message}")


def test_jammed_packing_passes_every_check(below_above):
    """phi = 0.90: jammed by all four tests (backbone, isostatic count, forces, and no zero mode
    beyond the translations on the rattler-free dof), for the frictionless and the frictional
    J; spectrum with expected_zero_modes = 2 stays silent."""
    n, _, p90 = below_above
    for model in (FREE, tr.thesis_hertz(1.0)):
        p = state_for(p90, model.kt)
        chk = tr.analysis.rigidity.jamming_check(p, model, spectral=True)
        assert chk.jammed and chk.message is None, chk.message
        assert chk.extra_zero_modes == 0
        assert chk.n_contacts >= chk.contacts_needed and chk.mean_force > chk.force_floor
        keep = find_rattlers(p, 2).dof_mask()
        if not model.frictional:
            keep &= xy_dof(n)
        with warnings.catch_warnings():
            warnings.simplefilter("error", tr.analysis.modes.UnjammedWarning)
            s, _ = tr.analysis.modes.spectrum(mx.jacobian(p, model), p.gmass.ravel(), keep=keep,
                                     expected_zero_modes=2)
        assert int(np.sum(~s.included)) == 2


def honeycomb(nx=7, ny=4, overlap=2e-3):
    """Monodisperse disks (d = 1) on a honeycomb lattice squeezed into a square box: every disk
    touches exactly 3 neighbours (Z = 3 > Z_Th = 2, so no rattler), below the frictionless
    isostatic Z_iso = 4 - 4/N but at the frictional 3 - 2/N.  Not force balanced (the check
    counts contacts; it does not need FB)."""
    a = 1.0 / (1.0 + overlap)
    cell = np.array([[0.0, 0.0], [math.sqrt(3) / 2, 0.5], [math.sqrt(3) / 2, 1.5], [0.0, 2.0]])
    pts = [(cell + [i * math.sqrt(3), j * 3.0]) * a for i in range(nx) for j in range(ny)]
    xy = np.concatenate(pts)
    L = 3.0 * ny * a
    xy[:, 0] *= L / (nx * math.sqrt(3) * a)          # square box: x squeezed by ~1 %
    n = len(xy)
    q = np.zeros((n, 3))
    q[:, :2] = xy + 0.25
    d = np.ones(n)
    return tr.Packing(q, np.zeros((n, 3)), d, d.copy(), d / 8, L, 0.0,
                      tr.kernel.neighbors.Contacts(0.3))


def test_hypostatic_backbone_is_reported():
    """Honeycomb (Z = 3 everywhere, nobody a rattler): the frictionless count reports a
    hypostatic backbone with the number of missing contacts; the frictional count (2 constraints
    per contact, 3 dof per grain) is satisfied, as for a frictional isostatic packing."""
    p = honeycomb()
    n = p.n
    chk = tr.analysis.rigidity.jamming_check(p, FREE)
    assert chk.n_backbone == n and chk.n_contacts == 3 * n // 2
    assert not chk.jammed
    need = 2 * n - 2
    assert chk.contacts_needed == need
    assert re.search(rf"hypostatic, Z = 3\.000 .*\({3 * n // 2} contacts found, {need} needed.*"
                     rf"at least {need - 3 * n // 2} floppy", chk.message), chk.message
    chk_f = tr.analysis.rigidity.jamming_check(p, tr.thesis_hertz(1.0))
    assert chk_f.frictional and chk_f.contacts_needed == math.ceil((3 * n - 2) / 2)
    assert chk_f.n_contacts >= chk_f.contacts_needed and chk_f.message is None


def square_lattice(k=4, overlap=1e-3):
    """k x k monodisperse disks on a square lattice, compressed by ``overlap`` along x and y:
    force balanced by symmetry, Z = 4 >= Z_iso, but the rows (columns) slide freely along x
    (y) — only the negative prestress term -f/r acts on these displacements."""
    L = k * (1.0 - overlap)
    a, b = np.meshgrid(np.arange(k), np.arange(k), indexing="ij")
    n = k * k
    q = np.zeros((n, 3))
    q[:, 0] = (a.ravel() + 0.5) * L / k
    q[:, 1] = (b.ravel() + 0.5) * L / k
    d = np.ones(n)
    return tr.Packing(q, np.zeros((n, 3)), d, d.copy(), d / 8, L, 0.0,
                      tr.kernel.neighbors.Contacts(0.3))


def test_floppy_rows_found_by_zero_mode_count():
    """Square lattice: backbone, isostatic count and forces all pass, yet the packing is not
    jammed; the spectral test counts the zero/negative modes: the k rows sliding along x and
    the k columns along y are 2k modes with lambda <= 0, minus the 2 translations: >= 2k - 2
    extra."""
    k = 4
    p = square_lattice(k)
    assert residual(p, FREE) < 1e-15          # FB by symmetry, to round-off
    assert tr.analysis.rigidity.jamming_check(p, FREE).jammed          # the counting tests pass ...
    chk = tr.analysis.rigidity.jamming_check(p, FREE, spectral=True)   # ... the zero-mode count does not
    assert not chk.jammed and chk.extra_zero_modes >= 2 * k - 2, chk
    assert re.search(r"not jammed: M\^-1 J has \d+ zero mode.*Compress to a higher phi",
                     chk.message)
    with pytest.warns(tr.analysis.modes.UnjammedWarning, match="beyond the 2 expected"):
        tr.analysis.modes.spectrum(mx.jacobian(p, FREE), p.gmass.ravel(), keep=xy_dof(p.n),
                          expected_zero_modes=2)
