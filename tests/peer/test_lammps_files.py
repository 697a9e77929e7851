"""Packings written by LAMMPS itself (write_data, write_dump) read by thesis_repro.store.interchange.

A 2D granular system is made natively in LAMMPS (random insertion of a 50:50 mixture of
diameters 1 and 1/1.4 at phi = 0.85 in a sheared triclinic box, tilt xy = 0.2 L, 100 steps of
gran/hooke/history dynamics with viscous damping), written with ``write_data`` and
``write_dump``, read back by our readers, and the forces compared with those LAMMPS computes
from the same file in a fresh instance (``read_data`` + ``run 0``; the data file holds no shear
history, so both codes start with xi_T = 0) and after one further step.

Tolerance 1e-12 relative: the same floating-point expressions in a different order agree to
round-off, and the positions in the file are LAMMPS's own doubles written with 17 significant
digits, so they are read exactly; measured: 4e-15 at the setup force and after one step
(84 contacts; the agreement tests of test_lammps_agreement.py see 1e-14..1e-12 over 200 steps).

The last two tests run ``analyze`` on a packing jammed by LAMMPS (64 disks compressed to
phi = 0.88 and sheared to gamma = 0.05 with fix deform and viscous damping; measured after
--relax: Z = 4.72, no rattlers, G = 0.30485 with k_T = k_N, simulated G within 6e-9 of the direct
solve) and on the same packing as a HOOMD-style float32 GSD frame.
"""
import math

import numpy as np
import pytest

import thesis_repro as tr
from thesis_repro.store.interchange import InterchangeError, read_lammps_data, read_lammps_dump
from lammps_bridge import final_force, new_lammps, pair_style_args

TOL = 1e-12
DT = 0.01
MODEL = tr.ContactModel(normal="hooke", kt=1.0)
N = 64
PHI = 0.85
TILT = 0.2


def _setup(lmp, L):
    lmp.commands_list([
        "units lj", "dimension 2", "atom_style sphere", "atom_modify map array sort 0 0.0",
        "boundary p p p", "comm_modify vel yes", "newton off",
    ])


def _pair_and_fixes(lmp, packing_for_args):
    lmp.commands_list([
        "neighbor 0.3 bin", "neigh_modify delay 0 every 1 check yes",
        "pair_style gran/hooke/history " + " ".join(
            repr(a) for a in pair_style_args(MODEL, packing_for_args)),
        "pair_coeff * *", f"timestep {DT!r}",
        "fix integ all nve/sphere disc", "fix twod all enforce2d",
    ])


def _by_id(lmp, n):
    ids = lmp.numpy.extract_atom("id")[:n]
    idx = np.empty(n, dtype=np.int64)
    idx[ids - 1] = np.arange(n)
    f = lmp.numpy.extract_atom("f")[idx, :2].copy()
    tq = lmp.numpy.extract_atom("torque")[idx, 2].copy()
    rm = lmp.numpy.extract_atom("rmass")[idx].copy()
    return f, tq, rm


@pytest.fixture(scope="module")
def lammps_files(tmp_path_factory):
    """A data file and a dump written by LAMMPS from its own 2D granular run."""
    d = tmp_path_factory.mktemp("lammps_files")
    area = (N // 2) * math.pi / 4 * (1.0 + 1.0 / 1.4**2)
    L = math.sqrt(area / PHI)
    lmp = new_lammps()
    try:
        _setup(lmp, L)
        lmp.commands_list([
            f"region box prism 0 {L!r} 0 {L!r} -0.5 0.5 {TILT * L!r} 0 0 units box",
            "create_box 2 box",
            f"create_atoms 1 random {N} 4321 box overlap 0.3",
            "set type 1 type/ratio 2 0.5 987",
            "set type 1 diameter 1.0", f"set type 2 diameter {1 / 1.4!r}",
            "set type 1 mass 1.0", f"set type 2 mass {1 / 1.4**2!r}",
            "velocity all create 1e-3 55 dist gaussian",
        ])
        _pair_and_fixes(lmp, None)
        lmp.commands_list(["fix visc all viscous 0.5", "run 100 post no", "unfix visc",
                           f"write_data {d / 'lmp.data'}",
                           f"write_dump all custom {d / 'lmp.dump'} id type x y z ix iy radius "
                           "mass vx vy omegaz modify format float %.17g"])
        n = lmp.get_natoms()
    finally:
        lmp.close()
    assert n == N
    return d / "lmp.data", d / "lmp.dump"


def _lammps_forces(data, nsteps):
    """Forces, torques and masses LAMMPS computes after read_data + run nsteps."""
    lmp = new_lammps()
    try:
        _setup(lmp, None)
        lmp.command(f"read_data {data}")
        _pair_and_fixes(lmp, None)
        lmp.command(f"run {nsteps} post no")
        return _by_id(lmp, N)
    finally:
        lmp.close()


def test_read_lammps_data_same_forces(lammps_files):
    """Our reading of LAMMPS's write_data file gives LAMMPS's forces (setup, xi_T = 0) to 1e-12:
    positions, diameters, box and tilt (gamma = xy / L) are read as LAMMPS holds them."""
    data, _ = lammps_files
    imp = read_lammps_data(data)
    p = imp.packing
    assert p.n == N and abs(p.gamma - TILT) < 1e-14
    f, tq, rm = _lammps_forces(data, 0)
    F, obs = tr.evaluate_forces(p.copy(), MODEL)
    assert obs["contacts"] > 60                       # a dense contact network was compared
    scale = np.abs(F).max()
    assert np.abs(F[:, :2] - f).max() < TOL * scale
    assert np.abs(F[:, 2] - 2 * tq / p.diam).max() < TOL * scale
    # LAMMPS's read_data sets m = density (4/3) pi r^3 also in 2D; our reader does the same
    # (products in a different order: a few ulp)
    assert np.abs(p.mass - rm).max() <= 4 * np.finfo(float).eps * rm.max()


def test_read_lammps_data_one_step(lammps_files):
    """One velocity-Verlet step from the file (velocities and angular velocities from its
    Velocities section) agrees with LAMMPS's step: tangential history and torques included."""
    data, _ = lammps_files
    p = read_lammps_data(data).packing
    f, tq, _ = _lammps_forces(data, 1)
    tr.velocity_verlet(p, MODEL, DT, 1)
    F = final_force(p, MODEL, DT)
    scale = np.abs(F).max()
    assert np.abs(F[:, 2]).max() > 1e-6 * scale       # the step built tangential forces
    assert np.abs(F[:, :2] - f).max() < TOL * scale
    assert np.abs(F[:, 2] - 2 * tq / p.diam).max() < TOL * scale


def test_read_lammps_dump_same_state(lammps_files):
    """LAMMPS's own custom dump (radius, mass, omegaz columns; 17 digits) reads to the same
    packing as its data file: positions and diameters bit for bit, masses as written, forces
    equal to LAMMPS's to 1e-12."""
    data, dump = lammps_files
    pd = read_lammps_data(data).packing
    imp = read_lammps_dump(dump)
    pu = imp.packing
    assert np.array_equal(pu.q, pd.q) and np.array_equal(pu.diam, pd.diam)
    assert pu.L == pd.L and abs(pu.gamma - pd.gamma) <= 4e-16
    f, tq, rm = _lammps_forces(data, 0)
    assert np.abs(pu.mass - rm).max() <= 4 * np.finfo(float).eps * rm.max()
    F, _ = tr.evaluate_forces(pu.copy(), MODEL)
    assert np.abs(F[:, :2] - f).max() < TOL * np.abs(F).max()


def test_lammps_3d_data_is_rejected(tmp_path):
    """A 3D system written by LAMMPS is refused with one line naming the file."""
    lmp = new_lammps()
    try:
        lmp.commands_list(["units lj", "atom_style sphere", "boundary p p p",
                           "region box block 0 5 0 5 0 5", "create_box 1 box",
                           "create_atoms 1 random 10 11 box", "set type 1 mass 1.0",
                           f"write_data {tmp_path / 'd3.data'}"])
    finally:
        lmp.close()
    with pytest.raises(InterchangeError, match="3D") as exc:
        read_lammps_data(tmp_path / "d3.data")
    assert "\n" not in str(exc.value) and "d3.data" in str(exc.value)


JAM_SCRIPT = """
region box block 0 {L0!r} 0 {L0!r} -0.5 0.5
create_box 2 box
create_atoms 1 random {n} 24680 box overlap 0.75 maxtry 1000
set type 1 type/ratio 2 0.5 1357
set type 1 diameter 1.0
set type 2 diameter {d2!r}
set type 1 mass 1.0
set type 2 mass {m2!r}
pair_style gran/hooke/history 1.0 0.0 1.0 0.0 0.0 0
pair_coeff * *
neighbor 0.3 bin
neigh_modify delay 0 every 1 check yes
timestep 0.01
fix nve all nve/sphere disc
fix twod all enforce2d
fix damp all viscous 0.5
fix comp all deform 1 x final 0 {L!r} y final 0 {L!r} remap x
run 10000
unfix comp
change_box all triclinic
fix shear all deform 1 xy final {xy!r} remap x
run 2000
unfix shear
run 10000
write_data {path}
"""


@pytest.fixture(scope="module")
def lammps_jammed(tmp_path_factory):
    """A frictionless packing jammed by LAMMPS: 64 disks compressed to phi = 0.88 by fix deform
    with viscous damping, sheared to gamma = 0.05, written by write_data."""
    n, phi = 64, 0.88
    area = (n // 2) * math.pi / 4 * (1.0 + 1.0 / 1.4**2)
    L = math.sqrt(area / phi)
    path = tmp_path_factory.mktemp("lammps_jammed") / "jammed.data"
    lmp = new_lammps()
    try:
        _setup(lmp, None)
        lmp.commands_list(JAM_SCRIPT.format(L0=L * math.sqrt(phi / 0.55), L=L, n=n,
                                            d2=1 / 1.4, m2=1 / 1.4**2, xy=0.05 * L,
                                            path=path).strip().splitlines())
    finally:
        lmp.close()
    return path


def test_analyze_packing_jammed_by_lammps(lammps_jammed, tmp_path):
    """thesis-repro analyze on LAMMPS's file: LAMMPS's damped run is not at F_Th (refused
    without relax), with --relax it is analysed into numbers and figures; the direct solve
    and the eigen-expansion agree (same linear system: cond(J) eps ~ 1e-10), and the simulated
    G agrees with them to 1e-4 (tests/test_rigidity.py's bound)."""
    from thesis_repro.app.analyze import AnalysisError, analyze
    from thesis_repro.app.cli import main
    with pytest.raises(AnalysisError, match="not force-balanced"):
        analyze(lammps_jammed, "harmonic", kt=1.0)
    res = analyze(lammps_jammed, "harmonic", kt=1.0, relax=True, simulate=True,
                  out=tmp_path / "rep")
    n = res.numbers
    assert n["jamming"]["jammed"] and abs(n["gamma"] - 0.05) < 1e-12
    assert n["input"]["format"] == "lammps-data"
    rg = n["rigidity"]
    assert rg["G_from"] == "direct solve" and rg["G"] > 0
    assert rg["G_eigen"] == pytest.approx(rg["G"], rel=1e-8)
    assert n["simulation"]["G"] == pytest.approx(rg["G"], rel=1e-4)
    for name in ("summary.json", "dos.png", "packing.png", "dos.csv"):
        assert (tmp_path / "rep" / name).is_file()
    assert main(["analyze", str(lammps_jammed), "--model", "harmonic", "--relax",
                 "--out", str(tmp_path / "cli")]) == 0


def test_analyze_hoomd_style_gsd(lammps_jammed, tmp_path):
    """The same packing as a GSD frame of HOOMD's float32 fields only (as other code writes
    one): analysed after --relax, G agrees with the data file's to 1e-3 — float32 moves each
    coordinate by <= 2^-24 L ~ 4e-7 d, i.e. ~1e-4 of the overlaps (~1e-2 d) that set G."""
    import gsd.hoomd
    from thesis_repro.app.analyze import analyze
    from thesis_repro.store.interchange import fold_into_cell
    p = read_lammps_data(lammps_jammed).packing
    L = p.L
    x, _ = fold_into_cell(p.q, L, p.offset)
    f = gsd.hoomd.Frame()
    f.configuration.dimensions = 2
    f.configuration.box = [L, L, 0.0, p.gamma, 0.0, 0.0]
    f.particles.N = p.n
    pos = np.zeros((p.n, 3))
    pos[:, 0] = x[:, 0] - 0.5 * L - 0.5 * p.offset
    pos[:, 1] = x[:, 1] - 0.5 * L
    f.particles.position = pos.astype(np.float32)
    f.particles.diameter = p.diam.astype(np.float32)
    f.particles.mass = p.mass.astype(np.float32)
    with gsd.hoomd.open(str(tmp_path / "h.gsd"), "w") as fh:
        fh.append(f)
    g = analyze(tmp_path / "h.gsd", "harmonic", kt=1.0, relax=True).numbers
    d = analyze(lammps_jammed, "harmonic", kt=1.0, relax=True).numbers
    assert any("float32" in a for a in g["assumptions"])
    assert g["rigidity"]["G"] == pytest.approx(d["rigidity"]["G"], rel=1e-3)
    assert g["jamming"]["Z"] == d["jamming"]["Z"]
