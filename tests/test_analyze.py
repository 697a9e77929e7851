"""thesis_repro.app.analyze (``analyze``) and the virial pressure, on N <= 32 packings.

The jammed packing is the one of tests/test_rigidity.py: N = 32 Hertz disks compressed to
phi = 0.90 (F_Th = 1e-14 at the snapshot), friction switched on (xi_T = 0).
"""
import json
import math

import numpy as np
import pytest

import thesis_repro as tr
from thesis_repro.store import interchange as ic
from thesis_repro.analysis import matrices as mx
from thesis_repro.app.analyze import AnalysisError, analyze
from thesis_repro.kernel.neighbors import Contacts
from thesis_repro.kernel.packing import Packing


@pytest.fixture(scope="module")
def jammed():
    snaps = tr.prepare(32, [0.90], tr.ContactModel(normal="hertz"), seed=5, increment=2e-2,
                       tol_intermediate=1e-10)
    p = snaps[0.90]
    tr.switch_on_friction(p)
    return p


@pytest.fixture(scope="module")
def report(jammed, tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    return analyze(jammed, "hertz", kt=1.0, simulate=True, out=out), out


# --- pressure ------------------------------------------------------------------------------------

def _square_lattice(n, a):
    """n x n equal discs (d = 1) on a square lattice of spacing a < 1 in a periodic box."""
    g = (np.arange(n) + 0.5) * a
    x, y = np.meshgrid(g, g)
    q = np.zeros((n * n, 3))
    q[:, 0], q[:, 1] = x.ravel(), y.ravel()
    d = np.ones(n * n)
    return Packing(q, np.zeros_like(q), d, d.copy(), d / 8, n * a, 0.0, Contacts())


@pytest.mark.parametrize("normal, law", [("hertz", lambda xn: xn**1.5), ("hooke", lambda xn: xn)])
def test_pressure_square_lattice(normal, law):
    """Square lattice, spacing a, overlap xi_N = d - a: every disc has 4 contacts (2N in all),
    each with f . r = f_N a, so P = (1/2L^2) 2N f_N a = f_N / a with L^2 = N a^2; the stress is
    isotropic, sigma_xx = sigma_yy = -P, sigma_xy = 0 (round-off)."""
    a = 0.97
    p = _square_lattice(4, a)
    model = tr.ContactModel(normal=normal, kt=1.0)
    P = tr.pressure(p, model)
    expect = law(1.0 - a) / a
    assert P == pytest.approx(expect, rel=1e-13)
    s = tr.stress_tensor(p, model)
    assert s[0, 0] == pytest.approx(-expect, rel=1e-13) and s[1, 1] == pytest.approx(-expect,
                                                                                      rel=1e-13)
    assert abs(s[0, 1]) < 1e-15 and abs(s[1, 0]) < 1e-15


def test_stress_tensor_xy_is_eq_3_16():
    """The xy element equals the package's other Eq. (3.16) implementations (kernel observable
    and contact arrays) in a sheared state with tangential history."""
    p = tr.new_packing(32, 0.86, seed=4)
    tr.step_strain(p, 0.2)
    p.v[:] = 0.01 * np.random.default_rng(1).standard_normal(p.v.shape)
    model = tr.ContactModel(normal="hooke", kt=1.0)
    tr.velocity_verlet(p, model.with_(damping="drag", eta=0.5), 0.01, 20)
    s = tr.stress_tensor(p, model)
    ref = tr.shear_stress(p, model)
    assert s[0, 1] == pytest.approx(ref, rel=1e-12)
    assert s[0, 1] == pytest.approx(mx.shear_stress(p, model), rel=1e-12)
    assert tr.pressure(p, model) > 0


# --- analyze a jammed packing --------------------------------------------------------------------

def test_jammed_report_numbers(report, jammed):
    res, _ = report
    n = res.numbers
    jm = n["jamming"]
    assert jm["jammed"] and jm["Z_backbone"] >= jm["Z_iso"]
    assert jm["Z"] <= jm["Z_touching"]
    assert n["phi"] == pytest.approx(0.90, rel=1e-12)
    assert n["pressure"] > 0
    rg = n["rigidity"]
    # direct solve and eigen-expansion of the same modes: the same linear system, agreement
    # limited by cond(J) eps (~1e6 * 1e-16, see tests/test_rigidity.py)
    assert rg["G_NA_eigen"] == pytest.approx(rg["G_NA"], rel=1e-8)
    assert rg["G"] == pytest.approx(rg["G_A"] + rg["G_NA"], rel=1e-14)
    # simulated G (Eq. 3.18): O(dgamma) nonlinearity and the F_Th floor, 1e-4 relative
    # (tests/test_rigidity.py::test_simulated_rigidity_matches_direct)
    assert n["simulation"]["G"] == pytest.approx(rg["G"], rel=1e-4)
    sp = n["spectrum"]
    assert sp["zero_modes"] == 2 and sp["warnings"] == []
    # D(omega) is normalised by the 3N modes: its integral is the fraction of modes kept
    width = res.dos["omega_hi"] - res.dos["omega_lo"]
    assert np.sum(res.dos["D"] * width) == pytest.approx(sp["modes_included"] / (3 * jammed.n),
                                                         rel=1e-12)
    lam = n["lambda_min"]
    assert lam["lambda_min_MJ"] == pytest.approx(sp["omega_min"] ** 2, rel=1e-12)
    assert lam["lambda_min_hessian"] is None          # Hertz tangential law: no Eq. 4.33 Hessian


def test_report_files(report):
    res, out = report
    for name in ("summary.json", "dos.csv", "modes.csv", "contacts.csv", "dos.png",
                 "packing.png"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    s = json.loads((out / "summary.json").read_text())
    assert {"versions", "git_commit", "host"} <= set(s["provenance"])
    assert s["rigidity"]["G"] == res.numbers["rigidity"]["G"]
    rows = (out / "modes.csv").read_text().splitlines()
    assert len(rows) == 1 + res.spectrum.lam.size


def test_analyze_file_equals_packing(report, jammed, tmp_path):
    """The GSD file holds the state exactly: the same numbers.  The LAMMPS data file holds it
    up to the fold into the cell (round-off of the coordinates, ~1e-16 L), and xi_T = 0 as the
    packing has: G agrees to the round-off amplified by the solve, 1e-9."""
    res, _ = report
    g = analyze(ic.write_gsd(jammed, tmp_path / "p.gsd"), "hertz", kt=1.0).numbers
    assert g["rigidity"]["G"] == res.numbers["rigidity"]["G"]
    assert g["input"]["format"] == "gsd" and len(g["input"]["sha256"]) == 64
    d = analyze(ic.write_lammps_data(jammed, tmp_path / "p.data"), "hertz", kt=1.0).numbers
    assert d["rigidity"]["G"] == pytest.approx(res.numbers["rigidity"]["G"], rel=1e-9)
    assert d["jamming"]["Z"] == res.numbers["jamming"]["Z"]
    assert any("xi_T = 0" in a for a in d["assumptions"])


def test_units_are_scaled(jammed):
    """A packing in other units (lengths x 2.5, masses x 3) is analysed in d = m = 1: the same
    phi, Z, G (lengths rescaled by the largest diameter: round-off only)."""
    p = jammed.copy()
    s, m = 2.5, 3.0
    p.q *= s
    p.L *= s
    p.diam = p.diam * s
    p.mass = p.mass * m
    p.inertia = p.inertia * m * s**2
    p.contacts = Contacts()
    a = analyze(jammed, "hertz", kt=1.0).numbers
    b = analyze(p, "hertz", kt=1.0).numbers
    assert b["units"]["length_d_in_input_units"] == s and b["units"]["mass_m_in_input_units"] == m
    assert b["phi"] == pytest.approx(a["phi"], rel=1e-14)
    assert b["jamming"]["Z"] == a["jamming"]["Z"]
    assert b["rigidity"]["G"] == pytest.approx(a["rigidity"]["G"], rel=1e-9)
    assert b["spectrum"]["omega_min"] == pytest.approx(a["spectrum"]["omega_min"], rel=1e-9)


def test_harmonic_with_relax(jammed):
    """The Hertz FB state is not force-balanced under the Hooke law: analyze refuses it without
    relax and relaxes it with relax=True; lambda_min of the Hessian (Eq. 4.33) is then given."""
    with pytest.raises(AnalysisError, match="not force-balanced") as exc:
        analyze(jammed, "harmonic", kt=0.5)
    assert exc.value.numbers["force_balance"]["residual"] > 1e-14
    n = analyze(jammed, "harmonic", kt=0.5, relax=True).numbers
    assert n["force_balance"]["relaxed"] and n["force_balance"]["residual"] < 1e-14
    assert n["lambda_min"]["lambda_min_hessian"] > 0
    assert n["lambda_min"]["lambda_min_MJ"] > 0


# --- what cannot be analysed ---------------------------------------------------------------------

def test_unjammed_is_refused():
    """Below jamming (phi = 0.80 < phi_J ~ 0.84) the FB state has no force-bearing backbone."""
    model = tr.ContactModel(normal="hertz")
    p = tr.random_start(32, model, seed=1)
    snap, _ = tr.compress(p, model, [0.80], increment=2e-2, tol_intermediate=1e-10)[0.80]
    tr.switch_on_friction(snap)
    with pytest.raises(AnalysisError, match="not jammed") as exc:
        analyze(snap, "hertz", kt=1.0)
    assert "\n" not in str(exc.value)
    jm = exc.value.numbers["jamming"]
    assert not jm["jammed"] and jm["Z"] <= jm["Z_touching"]


def test_cli_analyze(jammed, tmp_path, capsys):
    from thesis_repro.app.cli import main
    path = ic.write_lammps_data(jammed, tmp_path / "p.data")
    out = tmp_path / "rep"
    assert main(["analyze", str(path), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "G = " in text and "jammed" in text
    assert (out / "summary.json").is_file()
    bad = tmp_path / "bad.data"
    bad.write_text("LAMMPS data file\n\n2 atoms\n1 atom types\n0 5 xlo xhi\n0 5 ylo yhi\n"
                   "0 5 zlo zhi\n\nAtoms # sphere\n\n1 1 1 1 1 1 1\n2 1 1 1 3 3 2\n")
    assert main(["analyze", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "3D" in err
    assert main(["analyze", str(tmp_path / "missing.gsd")]) == 2
    assert "no such file" in capsys.readouterr().err


def test_polydisperse_is_analysed():
    """A continuous size distribution (d uniform in [0.5, 1]) needs nothing the contact laws
    lack (no size-dependent stiffness): it is analysed like the bidisperse mixture, with the
    direct solve and the eigen-expansion agreeing (same bound as above)."""
    rng = np.random.default_rng(8)
    n = 32
    d = rng.uniform(0.5, 1.0, n)
    d[0] = 1.0
    L = math.sqrt(np.sum(np.pi * d**2 / 4) / 0.6)
    q = np.zeros((n, 3))
    q[:, :2] = rng.uniform(0, L, (n, 2))
    p = Packing(q, np.zeros((n, 3)), d, d**2, d**4 / 8, L, 0.0, Contacts())
    model = tr.ContactModel("hertz")
    tr.fire(p, model, 1e-14, raise_on_failure=True)
    snap, _ = tr.compress(p, model, [0.90], increment=2e-2, tol_intermediate=1e-10)[0.90]
    tr.switch_on_friction(snap)
    num = analyze(snap, "hertz", kt=1.0).numbers
    assert num["diameters"]["distinct"] == n and num["jamming"]["jammed"]
    assert num["rigidity"]["G_eigen"] == pytest.approx(num["rigidity"]["G"], rel=1e-8)
