"""Speed of our kernel next to LAMMPS GRANULAR on the same work, one core.

* ``test_md_speed[N]``: the same N = 128, 1024, 4096, 16384 packing at phi = 0.90, Hooke normal
  law + linear tangential spring with history and projection, k_T = k_N = 1, dt = 0.01,
  2000 velocity-Verlet steps, no dissipation, no slip (LAMMPS: xmu = 1e4), small random initial
  velocities (std 1e-3).  LAMMPS: pair gran/hooke/history, fix nve/sphere disc, enforce2d,
  neighbor skin 0.3 (ours 0.3), its default atom sorting.  Reported: atom-steps/s of both and
  the ratio ours/LAMMPS (targets: >= 2.5 at N = 1024 and 4096, >= 2 at 16384).
* ``test_fire_speed[N]``: frictionless FIRE relaxation of one compression increment
  (phi 0.8999 -> 0.90, Phi = 1e-4) of the harmonic packing to max_i,alpha |F_i^alpha| < 1e-14
  (F_Th).  LAMMPS: pair harmonic/cut (E = k (r_c - r)^2 with k = k_N/2, r_c = (d_i + d_j)/2),
  min_style fire, ``min_modify norm inf`` (its ftol is then exactly our max-component
  criterion), FIRE constants mapped onto ours (velocity Verlet, dt 0.01, tmax 10, delaystep 5,
  dtgrow 1.1, dtshrink 0.5, alpha0 0.1, alphashrink 0.99, tmin 0, no half step back, dmax
  1 so that it never limits a step).  Reported: iterations, wall time, particle-iterations/s,
  the time ratio (target >= 2 at N = 1024 and 16384), the residual each code reached and the
  largest position difference of the two relaxed states.

Both benchmarks print one table with MD and FIRE rows side by side (``-s``), ratio and accuracy
in the same row; docs/kernel-speed.md holds the measured tables.

Run (one core; the benchmarks are skipped by default):

    OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 python -m pytest tests/benchmarks/test_peer_speed.py \
        --benchmark-only -p no:randomly -s

Packings are prepared by the package's own protocol (random start, compression in increments
of 1e-2 with FIRE to 1e-8 between increments and 1e-10 at phi = 0.8999) and cached under
``$THESIS_REPRO_BENCH_CACHE`` (default: <tmp>/thesis_repro_bench).
"""
import math
import os
import sys
import time
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "peer"))
from lammps_bridge import LAMMPS_AVAILABLE, LAMMPS_REASON, LammpsGranular, new_lammps  # noqa: E402

import thesis_repro as tr  # noqa: E402
from thesis_repro.kernel.neighbors import Contacts  # noqa: E402
from thesis_repro.kernel.packing import Packing  # noqa: E402

pytestmark = pytest.mark.skipif(not LAMMPS_AVAILABLE, reason=LAMMPS_REASON)

SIZES = [int(s) for s in os.environ.get("PEER_BENCH_SIZES", "128,1024,4096,16384").split(",")]
PHI0, PHI = 0.8999, 0.90
DT = 0.01
NSTEPS = 2000
#: FIRE iteration cap, the same for both codes: at N = 16384 (L ~ 104 d) F_Th = 1e-14 lies below
#: the force resolution of double-precision coordinates (k_N ulp(L) ~ 1.4e-14 per contact,
#: docs/kernel-speed.md), which LAMMPS's FIRE may not reach; ours then resolves the positions
#: below a double (integrate.FINE_NEEDED_ULPS).  The residual each reached is reported.
FIRE_MAX_ITER = int(os.environ.get("PEER_FIRE_MAX_ITER", "200000"))
CACHE = Path(os.environ.get("THESIS_REPRO_BENCH_CACHE",
                            Path(os.environ.get("TMPDIR", "/tmp")) / "thesis_repro_bench"))
_TABLE = {}


def _rounds(n):
    """Repetitions (the minimum time is reported: the machine is shared, noise only adds)."""
    return 3 if n <= 4096 else 1


def _one_core():
    for var in ("OMP_NUM_THREADS", "NUMBA_NUM_THREADS"):
        if os.environ.get(var) != "1":
            pytest.skip(f"run with {var}=1 (one-core comparison)")


def _harmonic_packing(n, seed=0):
    """Frictionless harmonic packing at phi = 0.8999 (tol 1e-10), cached as npz."""
    CACHE.mkdir(parents=True, exist_ok=True)
    path = CACHE / f"peer_hooke_{n}_{PHI0:.4f}_{seed}.npz"
    if path.exists():
        z = np.load(path)
        return Packing(z["q"], np.zeros_like(z["q"]), z["diam"], z["mass"], z["inertia"],
                       float(z["L"]), 0.0, Contacts())
    model = tr.ContactModel("hooke")
    p = tr.random_start(n, model, seed=seed)
    snap, _ = tr.compress(p, model, [PHI0], increment=1e-2, tol=1e-10,
                          tol_intermediate=1e-8)[PHI0]
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, q=snap.q, diam=snap.diam, mass=snap.mass, inertia=snap.inertia, L=snap.L)
    os.replace(tmp, path)
    return Packing(snap.q, np.zeros_like(snap.q), snap.diam, snap.mass, snap.inertia, snap.L,
                   0.0, Contacts())


def _print_table():
    """MD and FIRE rows side by side, each with the accuracy both codes reached."""
    rows = []
    for (kind, n), r in sorted(_TABLE.items()):
        if kind == "md":
            rows.append(f"| MD 2000 steps | {n:6d} | {1e9 / r['ours_rate']:.1f} ns/atom-step | "
                        f"{1e9 / r['lammps_rate']:.1f} ns/atom-step | {r['ratio']:.2f} | "
                        f"max |v_ours - v_LAMMPS| = {r['max_velocity_difference']:.1e} |")
        else:
            rows.append(f"| FIRE 1 increment | {n:6d} | {r['ours_s']:.3g} s ({r['ours_it']} it) | "
                        f"{r['lammps_s']:.3g} s ({r['lammps_it']} it) | {r['ratio']:.2f} | "
                        f"max |F|: ours {r['ours_residual']:.2e}, LAMMPS "
                        f"{r['lammps_residual']:.2e}; max |dq| {r['max_position_difference']:.1e} |")
    print(f"\n(load average {os.getloadavg()[0]:.1f})\n| benchmark | N | ours | LAMMPS | "
          "ours/LAMMPS speed | accuracy |\n|---|---|---|---|---|---|")
    print("\n".join(rows))


@pytest.mark.parametrize("n", SIZES)
def test_md_speed(benchmark, n):
    """2000 velocity-Verlet steps, ours next to LAMMPS gran/hooke/history (one core)."""
    _one_core()
    model = tr.ContactModel("hooke", kt=1.0)
    base = _harmonic_packing(n)
    tr.rescale_to(base, PHI)
    base.v[:] = 1e-3 * np.random.default_rng(1).standard_normal(base.v.shape)
    warm = base.copy()
    tr.velocity_verlet(warm, model, DT, 10)              # compile outside the timing
    p = base.copy()

    def ours():
        tr.velocity_verlet(p, model, DT, NSTEPS)

    rounds = _rounds(n)
    lm = LammpsGranular(base.copy(), model, DT, sort=True)
    t_o, t_l = [], []
    try:
        # interleaved rounds, CPU time of this process (LAMMPS runs in it as a library), so
        # both codes see the same machine load
        for r in range(rounds):
            t0 = time.process_time()
            ours()
            t_o.append(time.process_time() - t0)
            t0 = time.process_time()
            lm.run(NSTEPS)
            t_l.append(time.process_time() - t0)
            if r == 0:
                st = lm.state()
    finally:
        lm.close()
    benchmark.pedantic(ours, rounds=1, iterations=1)
    t_ours = min(t_o)
    t_lmp = min(t_l)
    # same work: after the first 2000 steps both states still agree (a sanity check)
    chk = base.copy()
    tr.velocity_verlet(chk, model, DT, NSTEPS)
    d = np.abs(st.v - chk.v[:, :2]).max()
    rate_o = n * NSTEPS / t_ours
    rate_l = n * NSTEPS / t_lmp
    res = dict(N=n, steps=NSTEPS, ours_s=t_ours, lammps_s=t_lmp, ours_rate=rate_o,
               lammps_rate=rate_l, ratio=rate_o / rate_l, max_velocity_difference=float(d),
               neighbor_builds=p.contacts.nbuild)
    benchmark.extra_info.update(res)
    _TABLE[("md", n)] = res
    _print_table()


def _lammps_fire(p, tol):
    """Relax ``p`` (frictionless harmonic) with LAMMPS min_style fire; returns
    (seconds, iterations, residual, positions)."""
    lmp = new_lammps()
    try:
        L = p.L
        dvals = np.unique(p.diam)
        types = np.searchsorted(dvals, p.diam) + 1
        cmds = ["units lj", "dimension 2", "atom_style atomic", "atom_modify map array",
                "boundary p p p", f"region box block 0 {L!r} 0 {L!r} -0.5 0.5 units box",
                f"create_box {len(dvals)} box", "pair_style harmonic/cut",
                "neighbor 0.3 bin", "neigh_modify delay 0 every 1 check yes"]
        for a in range(len(dvals)):
            m = float(p.mass[types == a + 1][0])
            cmds.append(f"mass {a + 1} {m!r}")
            for b in range(a, len(dvals)):
                rc = 0.5 * float(dvals[a] + dvals[b])
                cmds.append(f"pair_coeff {a + 1} {b + 1} 0.5 {rc!r}")
        lmp.commands_list(cmds)
        w = p.wrapped_positions()
        x3 = np.zeros((p.n, 3))
        x3[:, :2] = w
        lmp.create_atoms(p.n, list(range(1, p.n + 1)), types.tolist(), x3.ravel().tolist())
        lmp.commands_list([
            "fix twod all enforce2d", f"timestep {DT!r}", "thermo 0",
            "min_style fire",
            "min_modify norm inf dmax 1.0 integrator verlet tmax 10.0 tmin 0.0 delaystep 5 "
            "dtgrow 1.1 dtshrink 0.5 alpha0 0.1 alphashrink 0.99 vdfmax 100000000 "
            "halfstepback no initialdelay yes",
        ])
        t0 = time.perf_counter()
        lmp.command(f"minimize 0.0 {tol!r} {FIRE_MAX_ITER} {10 * FIRE_MAX_ITER}")
        t = time.perf_counter() - t0
        it = int(lmp.get_thermo("step"))
        fmax = float(lmp.get_thermo("fmax"))
        ids = lmp.numpy.extract_atom("id")[: p.n]
        x = np.empty((p.n, 2))
        x[ids - 1] = lmp.numpy.extract_atom("x")[: p.n, :2]
    finally:
        lmp.close()
    return t, it, fmax, x


@pytest.mark.parametrize("n", SIZES)
def test_fire_speed(benchmark, n):
    """One compression increment relaxed to F_Th = 1e-14 by our FIRE and LAMMPS's."""
    _one_core()
    free = tr.ContactModel("hooke")
    base = _harmonic_packing(n)
    tr.rescale_to(base, PHI)
    warm = base.copy()
    tr.fire(warm, free, 1e-3, max_iter=10)               # compile outside the timing
    status = {}

    def setup():
        status["p"] = base.copy()
        return (status["p"],), {}

    def ours(pp):
        status["st"] = tr.fire(pp, free, tr.F_TH, max_iter=FIRE_MAX_ITER)

    rounds = _rounds(n)
    t_o, runs = [], []
    for _ in range(rounds):                      # interleaved, CPU time (see test_md_speed)
        pp = setup()[0][0]
        t0 = time.process_time()
        ours(pp)
        t_o.append(time.process_time() - t0)
        t0 = time.process_time()
        runs.append(_lammps_fire(base.copy(), tr.F_TH))
        runs[-1] = (time.process_time() - t0,) + runs[-1][1:]
    benchmark.pedantic(ours, setup=setup, rounds=1, iterations=1)
    st = status["st"]
    p = status["p"]
    t_ours = min(t_o)
    t_lmp = min(r[0] for r in runs)
    _, it_l, res_l, x_l = runs[0]
    from lammps_bridge import lattice_residual
    dx, _ = lattice_residual(x_l, p.q[:, :2], p.L, 0.0)
    res = dict(N=n, ours_s=t_ours, ours_it=st.iterations, ours_residual=st.residual,
               ours_converged=st.converged, lammps_s=t_lmp, lammps_it=it_l,
               lammps_residual=res_l, ratio=t_lmp / t_ours,
               ours_rate=n * st.iterations / t_ours, lammps_rate=n * it_l / t_lmp,
               max_position_difference=float(np.abs(dx).max()))
    benchmark.extra_info.update(res)
    _TABLE[("fire", n)] = res
    _print_table()
