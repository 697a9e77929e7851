"""Paper-scale Chapter 4 AQS run of one sample, with a progress log (not collected by pytest).

N = 128 harmonic (``thesis_harmonic(1.0)``), the Ch. 4 start packing of seed 1
(``ch4_runs.start_packing``), Delta gamma_in = 1e-4, Delta gamma_Th = 1e-8, chapter config
(Hessian and Jacobian g, lambda_min "auto"), relaxer FIRE+Newton.  The run proceeds in chunks of
``--chunk`` accepted steps through its resumable checkpoint (bit for bit the uninterrupted run,
tests/test_aqs.py::test_resume_is_bit_for_bit); after each chunk one log line: gamma, accepted
states, trials, events, CPU seconds of this process (time.process_time, includes the checkpoint
I/O), wall seconds, load average, max residual of the accepted states.  At the end the records
and the event scalars are written to ``--out`` (npz).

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

from thesis_repro import aqs, ch4_runs


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--criterion", default="thesis", choices=aqs.PLASTIC_CRITERIA)
    ap.add_argument("--gamma-max", type=float, default=0.5)
    ap.add_argument("--dgamma-th", type=float, default=1e-8)
    ap.add_argument("--n", type=int, default=128)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--chunk", type=int, default=300)
    ap.add_argument("--log", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--checkpoint", default=None)
    a = ap.parse_args(argv)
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
