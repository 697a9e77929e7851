"""Round trips and failure modes of thesis_repro.store.interchange (LAMMPS data/dump, GSD).

The packing used is small (N = 32) and not force-balanced on purpose: overlaps, a sheared box
(gamma = 0.37), angular coordinates, velocities and live tangential histories after 30 steps of
frictional dynamics — every field a format can hold is nontrivial.
"""
import math

import numpy as np
import pytest

import thesis_repro as tr
from thesis_repro.store import interchange as ic

EPS = np.finfo(float).eps
HOOKE_FRIC = tr.ContactModel(normal="hooke", kt=1.0)


@pytest.fixture(scope="module")
def state():
    p = tr.new_packing(32, 0.86, seed=11)
    tr.step_strain(p, 0.37)
    rng = np.random.default_rng(2)
    p.v[:] = 0.01 * rng.standard_normal(p.v.shape)
    tr.velocity_verlet(p, tr.ContactModel(normal="hooke", kt=1.0, damping="drag", eta=0.5),
                       0.01, 30)
    assert np.count_nonzero(p.contacts.touch) > 20 and np.abs(p.contacts.xi).max() > 0
    assert np.abs(p.q[:, 2]).max() > 0
    return p


def _folded(p):
    f = p.copy()
    f.q[:, :2], _ = ic.fold_into_cell(p.q, p.L, p.offset)
    return f


def _forces(p, model):
    F, _ = tr.evaluate_forces(p.copy(), model)
    return F


def _no_history(p):
    c = p.copy()
    c.contacts.clear_history()
    return c


# --- GSD -----------------------------------------------------------------------------------------

def test_gsd_round_trip_is_exact(state, tmp_path):
    """Every array of the packing, the neighbor list and xi_T come back bit for bit from the
    float64 log chunks, hence identical forces (with the tangential history)."""
    path = ic.write_gsd(state, tmp_path / "p.gsd")
    imp = ic.read_gsd(path)
    p = imp.packing
    assert imp.history and imp.assumptions == []
    for name in ("q", "v", "diam", "mass", "inertia"):
        assert np.array_equal(getattr(p, name), getattr(state, name)), name
    assert p.L == state.L and p.gamma == state.gamma
    for name in ("pi", "pj", "xi", "touch"):
        assert np.array_equal(getattr(p.contacts, name), getattr(state.contacts, name)), name
    assert np.array_equal(_forces(p, HOOKE_FRIC), _forces(state, HOOKE_FRIC))


def test_gsd_hoomd_fields(state, tmp_path):
    """The HOOMD fields that OVITO reads describe the same packing: box [L, L, 0, gamma], the
    positions in HOOMD's centred cell (float32: 2^-24 relative), theta in the quaternion."""
    import gsd.hoomd
    path = ic.write_gsd(state, tmp_path / "p.gsd")
    with gsd.hoomd.open(str(path), "r") as fh:
        f = fh[0]
    L, g = state.L, state.gamma
    assert f.configuration.dimensions == 2
    np.testing.assert_allclose(f.configuration.box[:4], [L, L, 0, g], rtol=2**-23)
    x, img = ic.fold_into_cell(state.q, L, state.offset)
    pos = f.particles.position.astype(float)
    # unfold HOOMD's positions: cell centred on 0, then images a = (L, 0), b = (gamma L, L)
    un = np.column_stack([pos[:, 0] + 0.5 * L + 0.5 * g * L, pos[:, 1] + 0.5 * L])
    un[:, 0] += img[:, 0] * L + img[:, 1] * g * L
    un[:, 1] += img[:, 1] * L
    # float32 of coordinates up to ~L: |error| <= 2^-24 * (|x| + L) per term
    assert np.abs(un - state.q[:, :2]).max() < 4 * 2**-24 * 4 * L
    th = 2 * np.arctan2(f.particles.orientation[:, 3], f.particles.orientation[:, 0])
    wrapped = (state.theta + np.pi) % (2 * np.pi) - np.pi
    assert np.abs(th - wrapped).max() < 1e-6
    np.testing.assert_allclose(f.particles.diameter, state.diam, rtol=2**-24)


def test_gsd_from_other_code(state, tmp_path):
    """A GSD frame without our log (as HOOMD writes it) is read from the float32 fields with
    xi_T = 0, and says so; positions agree to float32 precision, modulo the lattice."""
    import gsd.hoomd
    path = ic.write_gsd(state, tmp_path / "p.gsd")
    with gsd.hoomd.open(str(path), "r") as fh:
        f = fh[0]
    f.log = {}
    with gsd.hoomd.open(str(tmp_path / "foreign.gsd"), "w") as fh:
        fh.append(f)
    imp = ic.read_gsd(tmp_path / "foreign.gsd")
    p = imp.packing
    assert not imp.history and any("xi_T = 0" in a for a in imp.assumptions)
    assert any("float32" in a for a in imp.assumptions)
    x, _ = ic.fold_into_cell(state.q, state.L, state.offset)
    y, _ = ic.fold_into_cell(p.q, p.L, p.offset)
    assert abs(p.L - state.L) <= 2**-24 * state.L
    assert abs(p.gamma - state.gamma) <= 2**-24
    d = y - x
    d -= p.L * np.round(d / p.L)        # a point near the cell edge may fold the other way
    assert np.abs(d).max() < 1e-5 * p.L
    np.testing.assert_allclose(p.q[:, 2], state.q[:, 2], rtol=1e-6, atol=1e-7)


def test_gsd_frames(state, tmp_path):
    """Frames appended to one file are read by index; -1 is the last."""
    a = state.copy()
    b = state.copy()
    tr.step_strain(b, 0.01)
    path = tmp_path / "t.gsd"
    ic.write_gsd(a, path, step=0)
    ic.write_gsd(b, path, step=10, append=True)
    assert ic.read_gsd(path, frame=0).packing.gamma == a.gamma
    last = ic.load(path)
    assert last.frame == 1 and last.step == 10 and np.array_equal(last.packing.q, b.q)
    with pytest.raises(ic.InterchangeError, match="frame 5"):
        ic.read_gsd(path, frame=5)


# --- LAMMPS data ---------------------------------------------------------------------------------

def test_lammps_data_round_trip(state, tmp_path):
    """Folded positions, diameters, box, gamma and translational velocities come back bit for
    bit; masses through LAMMPS's density to within 1 ulp (m -> m / V -> density V, two
    roundings); l = 0 and xi_T = 0 (not held by the format), so the forces equal those of the
    packing with its history cleared — bit for bit."""
    src = _folded(state)
    imp = ic.read_lammps_data(ic.write_lammps_data(src, tmp_path / "p.data"))
    p = imp.packing
    assert np.array_equal(p.q[:, :2], src.q[:, :2]) and np.all(p.q[:, 2] == 0)
    assert np.array_equal(p.diam, src.diam) and p.L == src.L and p.gamma == src.gamma
    assert np.array_equal(p.v[:, :2], src.v[:, :2])
    # v_l -> omega = 2 v_l / d -> d omega / 2: two roundings
    assert np.abs(p.v[:, 2] - src.v[:, 2]).max() <= 2 * EPS * np.abs(src.v[:, 2]).max()
    assert np.abs(p.mass / src.mass - 1).max() <= 2 * EPS
    assert np.abs(p.inertia / src.inertia - 1).max() <= 4 * EPS
    assert not imp.history and any("xi_T = 0" in a for a in imp.assumptions)
    assert np.array_equal(_forces(p, HOOKE_FRIC), _forces(_no_history(src), HOOKE_FRIC))
    # writing what was read and reading it again changes nothing that the format holds
    p2 = ic.read_lammps_data(ic.write_lammps_data(p, tmp_path / "q.data")).packing
    assert np.array_equal(p2.q, p.q) and np.array_equal(p2.diam, p.diam) and p2.gamma == p.gamma


def test_lammps_data_unfolded(state, tmp_path):
    """wrap=False writes the unwrapped coordinates (exact round trip); wrap=True folds them,
    which changes the forces only by the round-off of the fold: each coordinate moves by a
    lattice vector, |error| <= 2 ulp(L) per coordinate, so |dF| <= z k_N 8 ulp(L) with z <= 8
    overlapping partners (Hooke law, xi_T = 0)."""
    exact = ic.read_lammps_data(ic.write_lammps_data(state, tmp_path / "u.data", wrap=False))
    assert np.array_equal(exact.packing.q[:, :2], state.q[:, :2])
    model = tr.ContactModel(normal="hooke")
    assert np.array_equal(_forces(exact.packing, model), _forces(state, model))
    folded = ic.read_lammps_data(ic.write_lammps_data(state, tmp_path / "f.data"))
    ulp = np.spacing(state.L)
    assert np.abs(_forces(folded.packing, model) - _forces(state, model)).max() <= 64 * ulp
    un = ic.read_lammps_data(tmp_path / "f.data", unwrap=True).packing
    assert np.abs(un.q[:, :2] - state.q[:, :2]).max() <= 4 * np.spacing(np.abs(state.q).max())


def test_fold_into_cell_large_strain():
    """Folding works for an offset beyond L (gamma = 1.3) and for points many boxes away; a
    folded point is left unchanged by a second fold."""
    rng = np.random.default_rng(0)
    L, off = 7.0, 1.3 * 7.0
    q = rng.uniform(-30, 30, size=(200, 2))
    x, img = ic.fold_into_cell(q, L, off)
    assert np.all((x[:, 1] >= 0) & (x[:, 1] < L))
    s = x[:, 0] - off * x[:, 1] / L
    assert np.all((s >= -1e-12) & (s < L + 1e-12))
    back = x + img[:, :1] * np.array([L, 0]) + img[:, 1:] * np.array([off, L])
    assert np.abs(back - q).max() < 1e-12 * 60
    x2, img2 = ic.fold_into_cell(x, L, off)
    assert np.array_equal(x2, x) and not img2.any()


# --- LAMMPS dump ---------------------------------------------------------------------------------

def test_lammps_dump_round_trip(state, tmp_path):
    """Folded positions, angular coordinate l, diameters, masses and velocities come back
    bit for bit (17 digits) except qdot_l (through omega_z: two roundings); forces equal those
    of the packing without history."""
    src = _folded(state)
    path = ic.write_lammps_dump(src, tmp_path / "p.dump", step=7)
    imp = ic.read_lammps_dump(path)
    p = imp.packing
    assert imp.step == 7 and imp.frame == 0
    assert np.array_equal(p.q, src.q)
    for name in ("diam", "mass"):
        assert np.array_equal(getattr(p, name), getattr(src, name))
    assert p.L == src.L and abs(p.gamma - src.gamma) <= EPS
    assert np.abs(p.v[:, 2] - src.v[:, 2]).max() <= 2 * EPS * np.abs(src.v[:, 2]).max()
    assert np.array_equal(_forces(p, HOOKE_FRIC), _forces(_no_history(src), HOOKE_FRIC))


def test_lammps_dump_minimal_columns(tmp_path):
    """A dump with only id, x, y and radius (unsheared box): masses assumed m ~ d^2, l = 0."""
    txt = ("ITEM: TIMESTEP\n3\nITEM: NUMBER OF ATOMS\n3\nITEM: BOX BOUNDS pp pp pp\n"
           "0 10\n0 10\n-0.5 0.5\nITEM: ATOMS id x y radius\n"
           "2 4.0 4.0 0.25\n1 1.0 1.0 0.5\n3 7.0 7.0 0.5\n")
    (tmp_path / "m.dump").write_text(txt)
    imp = ic.load(tmp_path / "m.dump")
    p = imp.packing
    assert p.gamma == 0.0 and p.L == 10.0
    assert np.array_equal(p.diam, [1.0, 0.5, 1.0]) and np.array_equal(p.mass, [1.0, 0.25, 1.0])
    assert any("mass" in a for a in imp.assumptions)
    assert np.array_equal(p.q[:, :2], [[1, 1], [4, 4], [7, 7]])


def test_dump_frames(state, tmp_path):
    a = _folded(state)
    b = a.copy()
    b.q[:, 2] += 0.5
    path = tmp_path / "t.dump"
    ic.write_lammps_dump(a, path, step=0)
    ic.write_lammps_dump(b, path, step=5, append=True)
    assert np.array_equal(ic.read_lammps_dump(path, frame=0).packing.q, a.q)
    assert np.array_equal(ic.read_lammps_dump(path).packing.q, b.q)


def test_save_and_load_dispatch(state, tmp_path):
    for name in ("a.data", "a.dump", "a.gsd"):
        ic.save(state, tmp_path / name)
        assert ic.load(tmp_path / name).packing.n == state.n
    # format from content when the suffix says nothing
    (tmp_path / "x.bin").write_bytes((tmp_path / "a.gsd").read_bytes())
    assert ic.load(tmp_path / "x.bin").format == "gsd"
    with pytest.raises(ValueError, match="format"):
        ic.save(state, tmp_path / "a.xyz")


# --- what cannot be read -------------------------------------------------------------------------

_DATA = """LAMMPS data file

3 atoms
1 atom types

0 {lx} xlo xhi
0 10 ylo yhi
-0.5 0.5 zlo zhi
{tilt}
Atoms # {style}

1 1 1.0 1.9 1.0 1.0 {z1} 0 0 0
2 1 1.0 1.9 4.0 4.0 0 0 0 0
3 1 1.0 1.9 7.0 7.0 0 0 0 0
"""


@pytest.mark.parametrize("kw, match", [
    (dict(z1="0.3"), "3D"),
    (dict(lx="12"), "not square"),
    (dict(style="atomic"), "atom style"),
    (dict(tilt="1 0.5 0 xy xz yz"), "xz"),
])
def test_unreadable_data_files(tmp_path, kw, match):
    fields = dict(lx="10", tilt="", style="sphere", z1="0")
    fields.update(kw)
    path = tmp_path / "bad.data"
    path.write_text(_DATA.format(**fields))
    with pytest.raises(ic.InterchangeError, match=match) as exc:
        ic.load(path)
    assert "\n" not in str(exc.value) and "bad.data" in str(exc.value)


def test_good_data_file_template_reads(tmp_path):
    """The template of the failure cases is itself readable (so each case fails for its own
    reason)."""
    path = tmp_path / "ok.data"
    path.write_text(_DATA.format(lx="10", tilt="", style="sphere", z1="0"))
    p = ic.load(path).packing
    assert p.n == 3 and p.L == 10.0
    # m = density (4/3) pi r^3 with r = 0.5
    np.testing.assert_allclose(p.mass, 1.9 * 4 / 3 * math.pi / 8, rtol=1e-15)


@pytest.mark.parametrize("content, match", [
    (b"\x00\x01garbage", "not a LAMMPS data file"),
    (b"ITEM: TIMESTEP\n1\nITEM: NUMBER OF ATOMS\n2\n", "truncated"),
])
def test_garbage(tmp_path, content, match):
    path = tmp_path / "g.data" if b"ITEM" not in content else tmp_path / "g.dump"
    path.write_bytes(content)
    with pytest.raises(ic.InterchangeError, match=match):
        ic.load(path)


def test_box_too_small(tmp_path):
    """L must exceed twice the largest diameter (one image per pair within the cutoff)."""
    txt = ("ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n2\nITEM: BOX BOUNDS pp pp pp\n"
           "0 1.5\n0 1.5\n-0.5 0.5\nITEM: ATOMS id x y diameter\n1 0.2 0.2 1\n2 1 1 1\n")
    (tmp_path / "small.dump").write_text(txt)
    with pytest.raises(ic.InterchangeError, match="twice the largest diameter"):
        ic.load(tmp_path / "small.dump")


def test_missing_file_and_dump_without_sizes(tmp_path):
    with pytest.raises(ic.InterchangeError, match="no such file"):
        ic.load(tmp_path / "nope.data")
    txt = ("ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n2\nITEM: BOX BOUNDS pp pp pp\n"
           "0 10\n0 10\n-0.5 0.5\nITEM: ATOMS id x y\n1 1 1\n2 4 4\n")
    (tmp_path / "s.dump").write_text(txt)
    with pytest.raises(ic.InterchangeError, match="radius"):
        ic.load(tmp_path / "s.dump")


def test_gsd_3d_rejected(tmp_path):
    import gsd.hoomd
    f = gsd.hoomd.Frame()
    f.configuration.box = [10, 10, 10, 0, 0, 0]
    f.configuration.dimensions = 3
    f.particles.N = 2
    f.particles.position = np.array([[0, 0, 0], [1, 1, 1]], np.float32)
    with gsd.hoomd.open(str(tmp_path / "d3.gsd"), "w") as fh:
        fh.append(f)
    with pytest.raises(ic.InterchangeError, match="3D"):
        ic.load(tmp_path / "d3.gsd")
