"""Paper-scale Chapter 4 AQS run of one sample, with a progress log (not collected by pytest).

N = 128 harmonic (``thesis_harmonic(1.0)``), the Ch. 4 start packing of seed 1
(``ch4_runs.start_packing``), Delta gamma_in = 1e-4, Delta gamma_Th = 1e-8, chapter config
(Hessian and Jacobian g, lambda_min "auto"), relaxer FIRE+Newton.  The run proceeds in chunks of
``--chunk`` accepted steps through its resumable checkpoint (bit for bit the uninterrupted run,
tests/test_aqs.py::test_resume_is_bit_for_bit); after each chunk one log line: gamma, accepted
states, trials, events, CPU seconds of this process (time.process_time, includes the checkpoint
I/O), wall seconds, load average, max residual of the accepted states.  At the end the records
and the event scalars are written to ``--out`` (npz).

``--compare A.npz B.npz --upto G`` prints the comparison of two such runs on gamma <= G: events,
events that are stress decreases without contact change, sigma of B linearly interpolated at the
accepted strains of A (after the first event the runs do not visit the same strains), max
residual, CPU seconds (from the logs given with ``--compare-logs``).

Regenerate the measurement of /work/notes/readme_F.md::

    OPENBLAS_NUM_THREADS=1 THESIS_REPRO_RESULTS=/tmp/F_results timeout 3000 \\
        .venv/bin/python tests/benchmarks/aqs_paper_run.py --criterion rearrangement \\
        --gamma-max 0.5 --log /work/notes/F_run.log --out /tmp/F_rearr.npz
"""
from __future__ import annotations

import argparse
import os
import time

import numpy as np

from thesis_repro.protocols import aqs
from thesis_repro.studies import ch4_aqs as ch4_runs


def _log_cpu_at(log, gamma):
    """CPU seconds at ``gamma`` interpolated linearly between the log lines of a run."""
    rows = np.array([[float(x) for x in ln.split()[:5]] for ln in open(log)
                     if ln.strip() and not ln.startswith("#")])
    return float(np.interp(gamma, rows[:, 0], rows[:, 4])), float(rows[-1, 0])


def compare(a_path, b_path, upto, logs=(None, None)):
    """Print the comparison of two runs written by :func:`main` on gamma <= upto."""
    runs = []
    for path, log in zip((a_path, b_path), logs):
        with np.load(path) as d:
            R = {k[4:]: d[k] for k in d.files if k.startswith("rec_")}
            runs.append((str(d["criterion"]), R, float(d["cpu_s"]), log))
    recs = []
    for crit, R, cpu, log in runs:
        m = R["gamma"] <= upto + 1e-12
        s, ev = R["sigma"][m], R["event"][m] > 0
        ds = np.diff(s)
        nochange = (R["created"][m] + R["broken"][m])[1:] == 0
        ev1 = ev[1:]
        gdrop = (R["g_th"][m][:-1] - R["g_th"][m][1:]) > 1e-2
        cpu_at = _log_cpu_at(log, upto)[0] if log else float("nan")
        print(f"{crit}: gamma <= {upto}: accepted {m.sum() - 1}, events {ev1.sum()} (g drop "
              f"> 1e-2: {(ev1 & gdrop).sum()}), of which sigma decrease without contact change "
              f"{(ev1 & (ds < 0) & nochange).sum()} (with a contact opened by the affine step "
              f"{(ev1 & (ds < 0) & nochange & (R['affine_broken'][m][1:] > 0)).sum()}); accepted "
              f"non-event steps with a stress decrease {(~ev1 & (ds < 0)).sum()} (sum of those "
              f"decreases {-ds[~ev1 & (ds < 0)].sum():.3e} k_N); max residual "
              f"{np.nanmax(R['residual'][m]):.3e}; CPU to {upto} {cpu_at:.1f} s "
              f"(run total {cpu:.1f} s to gamma = {R['gamma'][-1]:.6f})")
        recs.append({k: v[m] for k, v in R.items()})
    # sigma of run B linearly interpolated at the accepted strains of run A (after the first
    # event the runs do not visit the same strains: the coarse steps restart at gamma_c+)
    A, B = recs
    inside = (A["gamma"] >= B["gamma"][0]) & (A["gamma"] <= B["gamma"][-1])
    A = {k: v[inside] for k, v in A.items()}
    sb = np.interp(A["gamma"], B["gamma"], B["sigma"])
    d = np.abs(A["sigma"] - sb)
    gev = np.concatenate([A["gamma"][A["event"] > 0], B["gamma"][B["event"] > 0]])
    far = np.array([np.all(np.abs(g - gev) > 2e-4) for g in A["gamma"]])
    first = A["gamma"][np.argmax(d > 0)] if np.any(d > 0) else float("nan")
    print(f"sigma({runs[1][0]}) interpolated at the {d.size} accepted strains of {runs[0][0]} "
          f"(gamma <= {upto}): max |dsigma| = {d.max():.3e} k_N, median {np.median(d):.3e}; "
          f"at the {far.sum()} strains > 2e-4 from any event of either run: max {d[far].max():.3e},"
          f" median {np.median(d[far]):.3e}; median |sigma| {np.median(np.abs(A['sigma'])):.3e} k_N;"
          f" first difference at gamma = {first:.6f}")
    for g0 in [x for x in (0.05, 0.1, 0.15, 0.2, 0.25, 0.3) if x <= upto]:
        k = np.argmin(np.abs(A["gamma"] - g0))
        print(f"  gamma = {A['gamma'][k]:.5f}: sigma {A['sigma'][k]:.6e} vs {sb[k]:.6e}")
    return d


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--compare", nargs=2, default=None)
    ap.add_argument("--compare-logs", nargs=2, default=(None, None))
    ap.add_argument("--upto", type=float, default=0.3)
    ap.add_argument("--criterion", default="thesis", choices=aqs.PLASTIC_CRITERIA)
    ap.add_argument("--gamma-max", type=float, default=0.5)
    ap.add_argument("--dgamma-th", type=float, default=1e-8)
    ap.add_argument("--n", type=int, default=128)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--chunk", type=int, default=300)
    ap.add_argument("--log")
    ap.add_argument("--out")
    ap.add_argument("--checkpoint", default=None)
    a = ap.parse_args(argv)
    if a.compare:
        compare(*a.compare, a.upto, a.compare_logs)
        return
    if not (a.log and a.out):
        ap.error("--log and --out are required for a run")
    model = ch4_runs.model_for("harmonic")
    start = ch4_runs.start_packing("harmonic", a.n, a.seed)
    cfg = aqs.AQSConfig(dgamma_in=1e-4, dgamma_th=a.dgamma_th, gamma_max=a.gamma_max,
                        jacobian_g=True, eig_expansion=False,
                        plastic_criterion=a.criterion)
    ck = a.checkpoint or f"{a.out}.ckpt.npz"
    if os.path.exists(ck):
        os.remove(ck)
    c0, w0 = time.process_time(), time.perf_counter()

    def log(msg):
        with open(a.log, "a") as f:
            f.write(msg + "\n")

    log(f"# {time.strftime('%Y-%m-%d %H:%M:%S', time.gmtime())} UTC  criterion={a.criterion} "
        f"N={a.n} seed={a.seed} gamma_max={a.gamma_max} dgamma_th={a.dgamma_th} "
        f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}")
    log("# gamma accepted trials events cpu_s wall_s load1 max_residual")
    while True:
        r = aqs.run_aqs(start, model, cfg, checkpoint=ck, stop_after=a.chunk,
                        checkpoint_every=a.chunk)
        R = r.records
        log(f"{R['gamma'][-1]:.8f} {R['gamma'].size - 1} {r.trials} {len(r.events)} "
            f"{time.process_time() - c0:.1f} {time.perf_counter() - w0:.1f} "
            f"{os.getloadavg()[0]:.2f} {np.nanmax(R['residual']):.3e}")
        if r.finished:
            break
    ev = np.array([e["scalars"] for e in r.events]).reshape(-1, len(aqs.EVENT_SCALARS))
    np.savez(a.out, **{f"rec_{k}": v for k, v in R.items()}, events=ev,
             cpu_s=time.process_time() - c0, trials=r.trials, criterion=a.criterion)
    log(f"# finished: gamma={R['gamma'][-1]:.8f} events={len(r.events)} trials={r.trials} "
        f"cpu_s={time.process_time() - c0:.1f}")
    os.remove(ck)


if __name__ == "__main__":
    main()
