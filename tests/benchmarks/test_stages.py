"""Every stage of the pipeline at several N: time, peak memory, cost exponent.

Summarised by ``thesis-repro bench -k stages`` (thesis_repro/app/bench.py): stage x N table of the
median time per operation and the peak memory, and the least-squares exponent a of t ~ N^a.

Packings.  Preparing a genuine FB packing of N >= 1024 costs many minutes (README: N = 1024 at
Phi = 1e-3 did not finish in 20 CPU-min), so every size here is a periodic tile
(:func:`thesis_repro.studies.appX_atlas.tile_packing`) of ONE N = 256 frictionless FB packing at phi = 0.90
(conftest.jammed_packing: increment 1e-2, intermediate tolerance 1e-8, then FIRE to
F_Th = 1e-14 here): N = 256, 1024, 4096, 16384 = 256 x 1, 4, 16, 64.  A tile has the contact
network of a real packing (same contacts per particle, same sparsity, same force balance), so
the per-particle costs (neighbor list, force, Verlet step, Jacobian, sparse LU fill-in of a 2-d
network, dense eigen-decomposition) are those of a genuine packing.  What a tile does NOT have
is disorder on scales beyond 256 grains: a strain or compression step of a tile stays periodic
with the base period, so FIRE needs as many iterations as at N = 256 (extra_info records them).
The exponents of the relaxation stages (FIRE after a strain step, compression increment, AQS
step) therefore measure the cost per iteration only; a genuine large packing needs more
iterations as N grows (longer wavelengths to relax).

Stages (models: thesis_hertz(1) for Ch. 3, thesis_harmonic(1) for Ch. 4, friction switched on
at the FB state so xi_T = 0):
  neighbor list build (neighbors.Contacts.rebuild); force evaluation (integrate.evaluate_forces,
  state untouched); velocity-Verlet step (10 steps per round, dt = 0.01 t0; time per step);
  FIRE relaxation to F_Th after a step strain Delta gamma = 1e-6 (Sec. 3.2); compression
  increment Phi = 1e-3 + FIRE to F_Th (frictionless Hertz, Sec. 2.3.2); Jacobian assembly
  (matrices.jacobian, Eq. 3.20); DOS (dense eigen pipeline modes.spectrum: eigen-decomposition
  of M^-1 J, psi, p_n; only N <= 1024 because it is O(N^3) in time and O(N^2) in memory:
  N = 1024 is a 3072 x 3072 problem, ~6-30 s, and N = 4096 would be 64x longer); rigidity
  (atlas.theory_G: rattler removal + sparse LU solve of J u = b, Eq. 3.33); AQS step (harmonic
  model: step strain 1e-4, FIRE+Newton to F_Th, theory g by the sparse Hessian solve, lambda_min
  by shift-invert ARPACK at every N so the exponent compares one method; N <= 4096, because
  at N = 16384 one call takes minutes on the loaded 2-core machine and the sparse paths at
  N = 16384 are covered by the rigidity stage).  Measured: at N = 4096 Newton stops at a force
  residual of 1.55e-14 (3 iterations) - the floor set by the spacing of double-precision
  coordinates in a box of side ~60 d is ~1e-14 (docs/kernel-speed.md) - so relax_to_fb falls back to FIRE, which takes
  ~2000 more iterations to reach 1e-14; this, not the linear algebra, steepens the AQS exponent.

Memory: thesis_repro.app.bench.measure_peak_memory on one extra call outside the timed rounds
(tracemalloc peak and resident-set high-water rise); extra_info["peak_MiB"].  For the FIRE
stages that call is capped at 300 iterations (same arrays every iteration, same peak).  Targets:
no quick-scale stage above 2 GiB, the N = 1024 dense eigen unit within 4 GiB, the sparse paths
at N = 16384 within 4 GiB.  The benchmarks assert only that each relaxation converged to F_Th
(the tile's G equals the base packing's G is recorded as an accuracy, not asserted).

Run: ``thesis-repro bench -k stages --cpu-time --markdown bench.md`` or
``OPENBLAS_NUM_THREADS=1 pytest tests/benchmarks/test_stages.py --benchmark-only -p no:randomly``
(6-12 minutes wall on 2 cores at load 8-12; the first run also prepares the two N = 256
packings, ~1-2 min, cached under $THESIS_REPRO_BENCH_CACHE).  On a shared machine use the CPU
timer (--cpu-time): wall medians of long calls include other processes' time slices and bend
the exponents upwards (measured at load 11: force a = 1.49 wall vs 0.93 CPU).
"""
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np
import pytest

import thesis_repro as tr
from thesis_repro.analysis import matrices as mx, modes as md, rigidity as rg
from thesis_repro.studies.appX_atlas import theory_G, tile_packing
from thesis_repro.app.bench import measure_peak_memory
from thesis_repro.protocols.relax import relax_to_fb

BASE_N = 256
SIZES = [256, 1024, 4096, 16384]
DOS_SIZES = [256, 1024]
AQS_SIZES = [256, 1024, 4096]   # N = 16384: minutes per call under the 2-core machine's load
STRAIN_STEP = 1e-6          # Ch. 3 step strain (Sec. 3.2)
COMPRESSION_STEP = 1e-3     # Phi
AQS_STEP = 1e-4             # Ch. 4 Delta gamma_in
DT = 0.01                   # t0
HERTZ = tr.thesis_hertz(1.0)
HERTZ0 = tr.ContactModel("hertz")
HARMONIC = tr.thesis_harmonic(1.0)
_cache = {}
_factory = {}
_warm = set()


@pytest.fixture(autouse=True)
def _packing_factory(packing_factory):
    """conftest.jammed_packing, for :func:`packing`."""
    _factory["f"] = packing_factory


def _base(normal):
    """The N = 256 frictionless FB packing relaxed to F_Th (cached per session)."""
    key = ("base", normal)
    if key not in _cache:
        p = _factory["f"](BASE_N, normal=normal)
        st = tr.fire(p, tr.ContactModel(normal), tr.F_TH)
        assert st.converged, f"base packing not relaxed: residual {st.residual:.2e}"
        _cache[key] = p
    return _cache[key]


def packing(n, normal="hertz", friction=True):
    """Tile of the N = 256 base to ``n`` grains (n / 256 a square); friction switched on."""
    reps = int(round(np.sqrt(n / BASE_N)))
    if reps * reps * BASE_N != n:
        raise ValueError(f"n must be 256 * k^2, got {n}")
    key = (n, normal, friction)
    if key not in _cache:
        p = tile_packing(_base(normal), reps)
        p.ensure_contacts()
        if friction:
            tr.switch_on_friction(p)
        _cache[key] = p
    return _cache[key].copy()


def _rounds(n, small=5):
    return {256: small, 1024: max(small // 2, 1), 4096: max(small // 4, 1)}.get(n, 1)


def _record(benchmark, stage, n, mem_fn, ops=1, **extra):
    _, mem = measure_peak_memory(mem_fn)
    benchmark.extra_info.update(stage=stage, N=n, ops=ops, base_N=BASE_N,
                                tiles=n // BASE_N, **extra, **mem)


@pytest.mark.parametrize("n", SIZES)
def test_stage_neighbor_list(benchmark, n):
    p = packing(n)
    c = p.contacts
    c.rebuild(p.q, p.diam, p.L, p.gamma)                       # compile
    f = lambda: c.rebuild(p.q, p.diam, p.L, p.gamma)           # noqa: E731
    benchmark.pedantic(f, rounds=_rounds(n, 20), iterations=1, warmup_rounds=1)
    _record(benchmark, "neighbor list build", n, f, pairs=int(c.pi.size),
            pairs_per_particle=c.pi.size / n)


@pytest.mark.parametrize("n", SIZES)
def test_stage_force(benchmark, n):
    p = packing(n)
    p.v[:] = 1e-4 * np.random.default_rng(1).standard_normal(p.v.shape)   # dashpots work
    _, obs = tr.evaluate_forces(p, HERTZ)                                  # compile
    f = lambda: tr.evaluate_forces(p, HERTZ)                               # noqa: E731
    benchmark.pedantic(f, rounds=_rounds(n, 20), iterations=5, warmup_rounds=1)
    _record(benchmark, "force evaluation (Hertz + history + dashpots)", n, f,
            contacts=int(obs["contacts"]), pairs=int(p.contacts.pi.size))


@pytest.mark.parametrize("n", SIZES)
def test_stage_verlet_step(benchmark, n):
    p = packing(n)
    p.v[:] = 1e-4 * np.random.default_rng(1).standard_normal(p.v.shape)
    steps = 10
    tr.velocity_verlet(p, HERTZ, DT, 2)                                    # compile
    f = lambda: tr.velocity_verlet(p, HERTZ, DT, steps)                    # noqa: E731
    benchmark.pedantic(f, rounds=_rounds(n, 10), iterations=1, warmup_rounds=1)
    _record(benchmark, "velocity-Verlet step (per step)", n, f, ops=steps, dt=DT)


MEMORY_PROBE_ITERATIONS = 300


def _relax_stage(benchmark, stage, n, prepare, relax, rounds, **extra):
    """Time ``relax(p)`` on a fresh ``prepare()`` state each round; record convergence.

    The memory probe runs ``relax(p, max_iter=MEMORY_PROBE_ITERATIONS)``: FIRE allocates the
    same arrays in every iteration, so the peak of the first 300 iterations is the peak of the
    whole relaxation, at a fraction of its cost (a full extra relaxation at N = 16384 takes
    ~40 s on the loaded machine)."""
    status = {}

    def setup():
        return (prepare(),), {}

    def run(p):
        status["st"] = relax(p)
        status["p"] = p

    if stage not in _warm:                                                 # compile once
        relax(prepare())
        _warm.add(stage)
    benchmark.pedantic(run, setup=setup, rounds=rounds, iterations=1)
    st = status["st"]
    _record(benchmark, stage, n, lambda: relax(prepare(), max_iter=MEMORY_PROBE_ITERATIONS),
            iterations=int(st.iterations), residual=float(st.residual),
            converged=bool(st.converged), memory_probe_iterations=MEMORY_PROBE_ITERATIONS,
            **extra)
    assert st.converged and st.residual < tr.F_TH, f"{stage} N={n}: residual {st.residual:.2e}"
    return status["p"]


@pytest.mark.parametrize("n", SIZES)
def test_stage_fire_after_strain(benchmark, n):
    base = packing(n)

    def prepare():
        p = base.copy()
        tr.step_strain(p, STRAIN_STEP)
        return p

    _relax_stage(benchmark, "FIRE to F_Th after strain step 1e-6", n, prepare,
                 lambda p, **kw: tr.fire(p, HERTZ, tr.F_TH, **kw), _rounds(n, 3),
                 dgamma=STRAIN_STEP)


@pytest.mark.parametrize("n", SIZES)
def test_stage_compression_increment(benchmark, n):
    base = packing(n, friction=False)

    def prepare():
        p = base.copy()
        tr.rescale_to(p, base.phi + COMPRESSION_STEP)
        return p

    _relax_stage(benchmark, "compression increment 1e-3 + FIRE to F_Th", n, prepare,
                 lambda p, **kw: tr.fire(p, HERTZ0, tr.F_TH, **kw), _rounds(n, 3),
                 increment=COMPRESSION_STEP)


@pytest.mark.parametrize("n", SIZES)
def test_stage_jacobian(benchmark, n):
    p = packing(n)
    mx.jacobian(p, HERTZ)                                                  # compile / warm
    f = lambda: mx.jacobian(p, HERTZ)                                      # noqa: E731
    J = benchmark.pedantic(f, rounds=_rounds(n, 5), iterations=1)
    _record(benchmark, "Jacobian assembly (sparse, Eq. 3.20)", n, f, nnz=int(J.nnz))


@pytest.mark.parametrize("n", DOS_SIZES)
def test_stage_dos(benchmark, n):
    p = packing(n)
    J = mx.jacobian(p, HERTZ).toarray()
    m = md.mass_vector(p)
    f = lambda: md.spectrum(J, m)                                          # noqa: E731
    if n <= 256:
        spec, _ = benchmark.pedantic(f, rounds=2, iterations=1)
        _, mem = measure_peak_memory(f)
    else:
        # one round, memory probed in the timed call itself (a second 3072 x 3072
        # decomposition would double the cost; tracemalloc's overhead is per allocation,
        # negligible next to LAPACK's O(N^3) work on a few large arrays)
        (spec, _), mem = benchmark.pedantic(lambda: measure_peak_memory(f), rounds=1,
                                            iterations=1)
        mem["memory_probe_in_timed_round"] = True
    benchmark.extra_info.update(stage="DOS (dense eigen pipeline)", N=n, ops=1, base_N=BASE_N,
                                tiles=n // BASE_N, dof=3 * n, method=spec.method,
                                eig_residual=float(spec.residual),
                                modes_included=int(spec.included.sum()), **mem)


@pytest.mark.parametrize("n", SIZES)
def test_stage_rigidity(benchmark, n):
    p = packing(n)
    g_base = _cache.setdefault(("G", "base"), theory_G(packing(BASE_N), HERTZ))
    f = lambda: theory_G(p, HERTZ)                                         # noqa: E731
    G = benchmark.pedantic(f, rounds=_rounds(n, 3), iterations=1)
    # a tile's linear response is the periodic repetition of the base's (atlas.tile_packing)
    _record(benchmark, "rigidity G (rattlers + sparse LU solve)", n, f, G=float(G),
            G_rel_diff_vs_base=abs(G - g_base) / abs(g_base))


def _aqs_step(base):
    p = base.copy()
    tr.step_strain(p, AQS_STEP)
    st = relax_to_fb(p, HARMONIC, tr.F_TH, method="fire+newton")
    g = rg.rigidity(p, HARMONIC, matrix="hessian", stress="sym").G
    lam = rg.lambda_min(p, HARMONIC, method="shift-invert")
    return st, g, lam


@pytest.mark.parametrize("n", AQS_SIZES)
def test_stage_aqs_step(benchmark, n):
    base = packing(n, normal="hooke")
    if "aqs_base" not in _cache:
        _cache["aqs_base"] = _aqs_step(packing(BASE_N, normal="hooke"))   # compile + reference
    _, g_ref, lam_ref = _cache["aqs_base"]
    st, g, lam = benchmark.pedantic(lambda: _aqs_step(base), rounds=_rounds(n, 3),
                                    iterations=1)
    _record(benchmark, "AQS step (strain 1e-4 + FIRE+Newton + g + lambda_min)", n,
            lambda: _aqs_step(base), iterations=int(st.iterations), residual=float(st.residual),
            converged=bool(st.converged), relaxer=st.method, g=float(g),
            g_rel_diff_vs_base=abs(g - g_ref) / abs(g_ref), lambda_min=float(lam),
            lambda_min_base=float(lam_ref))
    assert st.converged and st.residual < tr.F_TH, f"AQS N={n}: residual {st.residual:.2e}"
