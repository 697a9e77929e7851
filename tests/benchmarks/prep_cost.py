"""Cost of one frictionless preparation path, logged per increment.

Random start at phi = 0.6 (FIRE to F_Th), then compression in increments ``--increment`` with
the relaxer ``--relaxer`` ("fire": the thesis's FIRE; "fire+newton":
relaxers.relax_frictionless) to ``--tol-mid`` after each increment and to F_Th = 1e-14 at the
snapshots (Chapter 3's phi = 0.83 ... 0.90 by default); ``--model`` hertz or hooke.  The
thesis's path is ``--increment 1e-4 --tol-mid 1e-14`` (F_Th after every increment).  Every increment writes one line to the log (phi, FIRE
iterations, residual, CPU seconds); at the end the CPU time is summed per phi range and each
snapshot's contact number, energy and pressure-like sum are printed.  CPU time is
``time.process_time`` (one thread: set NUMBA_NUM_THREADS=1, OPENBLAS_NUM_THREADS=1).

Run (long at N = 1024; put it in the background with a timeout)::

    NUMBA_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 nohup nice -n 10 timeout 3000 \
        python tests/benchmarks/prep_cost.py --n 1024 --increment 1e-4 --tol-mid 1e-14 \
        --relaxer fire+newton --model hertz --log prep_1024.log &

``--dt-max`` replaces FIRE's dt_max (thesis: 0.1 t0) for every relaxation of the path.
"""
import argparse
import json
import os
import sys
import time

import numpy as np

import thesis_repro as tr
from thesis_repro.kernel.integrate import FireParams

RANGES = [(0.0, 0.80), (0.80, 0.83), (0.83, 0.845), (0.845, 0.87), (0.87, 0.901)]


def snapshot_summary(p, model, rigidity=False):
    """phi, Z = 2 (contacts) / N (rattlers included), elastic energy, sigma_xy, max |F|; with
    ``rigidity`` also G = G_A + G_NA by the direct linear response (rigidity.linear_response)
    of the frictionless snapshot and of the same snapshot with friction k_T/k_N = 1 switched on
    (theta = 0, xi_T = 0, thesis_hertz)."""
    F, obs = tr.evaluate_forces(p, model, v=np.zeros_like(p.v), update=False)
    from thesis_repro.analysis.contacts import contact_geometry
    g = contact_geometry(p, model)
    fn = model.kn * (g.xn ** 1.5 if model.normal == "hertz" else g.xn)
    out = dict(phi=p.phi, Z=2.0 * obs["contacts"] / p.n, energy=obs["energy"],
               sigma_xy=obs["sigma_xy"], residual=float(np.abs(F).max()),
               pressure=float(np.sum(fn * g.r) / (2 * p.L**2)))
    if rigidity:
        from thesis_repro.analysis.rigidity import linear_response
        out["G_frictionless"] = float(linear_response(p, model, eigen=False,
                                                      thesis=False)["G_direct"])
        pf = p.copy()
        tr.switch_on_friction(pf)
        out["G_kt1"] = float(linear_response(pf, tr.thesis_hertz(1.0), eigen=False,
                                             thesis=False)["G_direct"])
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1024)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--increment", type=float, default=1e-3)
    ap.add_argument("--tol-mid", type=float, default=1e-10)
    ap.add_argument("--phis", type=str, default="0.83,0.84,0.85,0.86,0.87,0.88,0.89,0.90")
    ap.add_argument("--dt-max", type=float, default=None)
    ap.add_argument("--model", choices=("hertz", "hooke"), default="hertz")
    ap.add_argument("--relaxer", choices=("fire", "fire+newton"), default="fire")
    ap.add_argument("--log", type=str, default="-")
    ap.add_argument("--save", type=str, default=None)
    ap.add_argument("--rigidity", action="store_true",
                    help="G of the last snapshot (not counted in the preparation CPU time)")
    a = ap.parse_args(argv)
    phis = [float(x) for x in a.phis.split(",")]
    model = tr.ContactModel(a.model)
    params = FireParams() if a.dt_max is None else FireParams(dt_max=a.dt_max)
    log = sys.stdout if a.log == "-" else open(a.log, "a", buffering=1)
    warm = tr.random_start(16, model, seed=0)             # numba compile outside the timing
    tr.compress(warm, model, [0.9], increment=2e-2, relaxer=a.relaxer)
    snapshot_summary(warm, model)
    warm.copy()
    load = os.getloadavg()
    print(f"# N={a.n} seed={a.seed} model={a.model} relaxer={a.relaxer} "
          f"increment={a.increment} tol_mid={a.tol_mid} dt_max={params.dt_max} phis={phis} "
          f"load={load}", file=log)
    c0 = time.process_time()
    w0 = time.perf_counter()
    p = tr.random_start(a.n, model, seed=a.seed)
    print(f"random_start cpu={time.process_time() - c0:.2f}s", file=log)
    rows = []
    last = [time.process_time()]
    snaps = {}
    excluded = [0.0]                                    # CPU of the summaries (not preparation)

    def on_inc(phi, st):
        t = time.process_time()
        rows.append((phi, st.iterations, st.residual, t - last[0]))
        print(f"{phi:.5f} it={st.iterations} res={st.residual:.2e} cpu={t - last[0]:.3f}s "
              f"[{st.method}] "
              f"total_cpu={t - c0 - excluded[0]:.1f}s wall={time.perf_counter() - w0:.1f}s", file=log)
        last[0] = t

    def on_snap(phi, snap, st):
        t = time.process_time()
        snaps[phi] = snap
        s = snapshot_summary(snap, model, rigidity=a.rigidity and phi == max(phis))
        print(f"SNAPSHOT {json.dumps(s)} load={os.getloadavg()}", file=log)
        last[0] = time.process_time()                   # the summary is not preparation cost
        excluded[0] += last[0] - t

    tr.compress(p, model, phis, increment=a.increment, tol=tr.F_TH, tol_intermediate=a.tol_mid,
                fire_params=params, on_increment=on_inc, on_snapshot=on_snap,
                relaxer=a.relaxer)
    total = time.process_time() - c0 - excluded[0]
    print(f"# total cpu={total:.1f}s wall={time.perf_counter() - w0:.1f}s "
          f"load={os.getloadavg()}", file=log)
    for lo, hi in RANGES:
        sel = [r for r in rows if lo <= r[0] < hi]
        print(f"# range [{lo}, {hi}): increments={len(sel)} "
              f"iterations={sum(r[1] for r in sel)} cpu={sum(r[3] for r in sel):.1f}s", file=log)
    snap_cpu = sum(r[3] for r in rows if any(abs(r[0] - x) < 1e-12 for x in phis))
    print(f"# snapshots (to F_Th): cpu={snap_cpu:.1f}s", file=log)
    if a.save:
        np.savez(a.save, **{f"q_{phi:.4f}": s.q for phi, s in snaps.items()},
                 **{f"L_{phi:.4f}": np.array(s.L) for phi, s in snaps.items()},
                 diam=p.diam, rows=np.array(rows))


if __name__ == "__main__":
    main()
