"""Ensemble of the frictionless preparation path for one relaxer, one JSON line per seed, and
the comparison of two such ensembles.

The thesis's path (random start at phi = 0.6, Phi = 1e-4, F_Th = 1e-14 after every increment)
with ``relaxer`` "fire" (the thesis's FIRE) or "fire+newton" (relaxers.relax_frictionless),
snapshots at phi = 0.84 ... 0.90, each seed summarised by relaxers.ensemble_record (CPU seconds,
phi_J, and per snapshot Z after rattler removal, rattlers, pressure, G frictionless and with
k_T/k_N = 1, residual)::

    NUMBA_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 nohup nice -n 10 \\
        python tests/benchmarks/prep_ensemble.py 128 hertz fire 1,2,3 out.jsonl &

    python tests/benchmarks/prep_ensemble.py compare fire.jsonl fire+newton.jsonl

``compare`` prints relaxers.compare_ensembles as a markdown table (docs/relaxer-speed.md).
"""
import json
import os
import sys

import numpy as np

import thesis_repro as tr
from thesis_repro.protocols import relax as rx


def load(paths):
    recs = {}
    for path in paths.split(","):
        with open(path) as fh:
            for line in fh:
                if line.strip():
                    r = json.loads(line)
                    recs[r["seed"]] = r
    return [recs[s] for s in sorted(recs)]


def compare(a_paths, b_paths):
    a, b = load(a_paths), load(b_paths)
    out = rx.compare_ensembles(a, b)
    print(f"a = {a[0]['relaxer']} (seeds {[r['seed'] for r in a]}), "
          f"b = {b[0]['relaxer']} (seeds {[r['seed'] for r in b]})\n")
    print("| quantity | a: mean ± sd (n) | b: mean ± sd (n) | z = (<b> - <a>) / SE "
          "| paired <b - a> | paired z |")
    print("|---|---|---|---|---|---|")
    for k, r in out["rows"].items():
        print(f"| {k} | {r['mean_a']:.4g} ± {r['sd_a']:.2g} ({r['n_a']}) | "
              f"{r['mean_b']:.4g} ± {r['sd_b']:.2g} ({r['n_b']}) | {r['z']:+.2f} | "
              f"{r['paired_mean']:+.3g} | {r['paired_z']:+.2f} |")
    ca, cb = np.array([r["cpu"] for r in a]), np.array([r["cpu"] for r in b])
    print(f"| CPU per seed [s] | {ca.mean():.4g} ± {ca.std(ddof=1):.2g} | "
          f"{cb.mean():.4g} ± {cb.std(ddof=1):.2g} | | | |")
    res = max(s["residual"] for r in a + b for s in r["snaps"].values())
    print(f"\nlargest snapshot residual: {res:.4e}; |z| > 3: {out['different'] or 'none'}")


def main(argv):
    if argv[0] == "compare":
        return compare(argv[1], argv[2])
    n, normal, relaxer, seeds, out = int(argv[0]), argv[1], argv[2], argv[3], argv[4]
    model = tr.ContactModel(normal)
    warm = tr.random_start(16, model, seed=0)                 # numba compile outside the timing
    tr.compress(warm, model, [0.9], increment=2e-2, relaxer=relaxer)
    for seed in (int(x) for x in seeds.split(",")):
        rec = rx.ensemble_record(n, model, relaxer, seed)
        rec["load"] = os.getloadavg()
        with open(out, "a") as fh:
            fh.write(json.dumps(rec) + "\n")
        print(seed, relaxer, f"cpu={rec['cpu']:.1f}", rec["phiJ"], flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
