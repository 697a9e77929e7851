"""Ensemble of the frictionless preparation path for one relaxer, one JSON line per seed.

The thesis's path (random start at phi = 0.6, Phi = 1e-4, F_Th = 1e-14 after every increment)
with ``relaxer`` "fire" (the thesis's FIRE) or "fire+newton" (relaxers.relax_frictionless),
snapshots at phi = 0.84 ... 0.90.  Per seed: CPU seconds, phi_J (first increment whose FB state
has pressure > 1e-12), and per snapshot Z on the backbone after iterated rattler removal
(Z_Th = 2), rattlers, pressure (half the trace of the virial stress, (1/2L^2) sum f_N r), the
direct linear-response G of the frictionless snapshot and of the snapshot with k_T/k_N = 1
switched on (NaN when not jammed), residual.  docs/relaxer-speed.md compares the relaxers.

    NUMBA_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 nohup nice -n 10 \\
        python tests/benchmarks/prep_ensemble.py 128 hertz fire 1,2,3 out.jsonl &
"""
import json
import os
import sys
import time

import numpy as np

import thesis_repro as tr
from thesis_repro.analysis.contacts import contact_geometry
from thesis_repro.analysis.rattlers import find_rattlers
from thesis_repro.analysis.rigidity import linear_response

PHIS = [0.84, 0.85, 0.86, 0.87, 0.88, 0.89, 0.90]


def pressure(p, model):
    g = contact_geometry(p, model)
    fn = model.kn * (g.xn ** 1.5 if model.normal == "hertz" else g.xn)
    return float(np.sum(fn * g.r) / (2 * p.L ** 2))


def summary(p, model):
    rat = find_rattlers(p, 2)
    keep = ~rat.rattler
    z = float(rat.z[keep].sum() / max(keep.sum(), 1))
    try:
        G0 = float(linear_response(p, model, eigen=False, thesis=False)["G_direct"])
        pf = p.copy()
        tr.switch_on_friction(pf)
        fm = tr.thesis_hertz(1.0) if model.normal == "hertz" else tr.thesis_harmonic(1.0)
        G1 = float(linear_response(pf, fm, eigen=False, thesis=False)["G_direct"])
    except ValueError:          # not jammed: no backbone
        G0 = G1 = float("nan")
    return dict(phi=p.phi, Z=z, rattlers=int(rat.count), P=pressure(p, model), G0=G0, G_kt1=G1,
                residual=tr.protocols.prepare.residual(p, model))


def main(argv):
    n, normal, relaxer, seeds, out = int(argv[0]), argv[1], argv[2], argv[3], argv[4]
    model = tr.ContactModel(normal)
    warm = tr.random_start(16, model, seed=0)                 # numba compile outside the timing
    tr.compress(warm, model, [0.9], increment=2e-2, relaxer=relaxer)
    for seed in (int(x) for x in seeds.split(",")):
        p = tr.random_start(n, model, seed=seed)
        state = {"phiJ": None}

        def on_inc(phi, st, p=p):
            if state["phiJ"] is None and pressure(p, model) > 1e-12:
                state["phiJ"] = phi

        c0 = time.process_time()
        snaps = tr.compress(p, model, PHIS, increment=1e-4, tol=tr.F_TH, relaxer=relaxer,
                            on_increment=on_inc)
        cpu = time.process_time() - c0
        rec = dict(seed=seed, n=n, normal=normal, relaxer=relaxer, cpu=cpu, phiJ=state["phiJ"],
                   load=os.getloadavg(),
                   snaps={f"{phi:.2f}": summary(s, model) for phi, (s, _) in snaps.items()})
        with open(out, "a") as fh:
            fh.write(json.dumps(rec) + "\n")
        print(seed, relaxer, f"cpu={cpu:.1f}", state["phiJ"], flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
