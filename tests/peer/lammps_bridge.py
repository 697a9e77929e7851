"""Bridge between a :class:`thesis_repro.Packing` and LAMMPS's GRANULAR package.

Writes one of our packings into a LAMMPS instance (``atom_style sphere``, ``dimension 2``,
``fix enforce2d``, ``fix nve/sphere disc``, ``pair_style gran/hooke/history``, periodic square
box; a triclinic box with tilt ``xy = gamma L`` for a sheared packing, ``fix deform xy erate``
with ``remap v`` for a shear rate), runs it, and reads back positions, velocities, angular
velocities, forces, torques and the per-contact tangential forces (``compute pair/local p1 p2``
with ``compute property/local patom1 patom2``).  Only the test-suite uses it; the kernel never
imports LAMMPS.

Convention map (verified against ``src/GRANULAR/pair_gran_hooke_history.cpp`` and
``src/fix_nve_sphere.cpp`` of LAMMPS; see ``/work/notes/peer_readme.md``)

==========================  ==================================  =================================
quantity                    thesis_repro                        LAMMPS (units lj, 2d)
==========================  ==================================  =================================
rotation coordinate         l_i = d_i theta_i / 2, qdot_l       omega_z = 2 qdot_l / d_i
generalized rot. force      F~^l = 2 T / d_i                    torque_z = F~^l d_i / 2
normal force                k_N xi_N n                          kn (r_i + r_j - r) n  (kn = k_N)
tangential spring           -k_T xi_T                           -kt shear             (kt = k_T)
contact dashpots            -eta v_N, -eta v_T (absolute)       -meff gamma_n v_N, -meff gamma_t
                                                                v_T, meff = m_i m_j/(m_i+m_j):
                                                                exact only if all m_i = m, then
                                                                gamma_n = gamma_t = 2 eta / m
drag                        -eta m_i v_i, -eta (4I/d^2) qdot_l  fix viscous eta m (per type) and
                                                                fix viscous/sphere eta I (per
                                                                type)
no slip (mu = inf)          slip test skipped                   xmu = 1e4 (largest allowed): the
                                                                cap still applies when
                                                                |f_T| > 1e4 |f_N|
velocity in the force       half-step Q, Eq. (2.43)             v after the first half kick (same)
history increment           dq_T = tangential part of dt Q      shear += vtr dt (same), then
                            (+ u dl), then projection           projection ("rotate") (same)
slip rescale                xi = s xi + (s-1) eta v_T / k_T     same with eta -> meff gamma_t
first force of a run        update=True, dq = 0 (projects xi)   setup: shear not updated; if
                                                                |shear| = 0 and the cap applies
                                                                LAMMPS zeroes f_T (we cap it)
sheared images              offset gamma L, image velocity      tilt xy; remap v shifts ghost
                            gamma_dot L, gamma(t + dt) used     velocities by h_rate; fix deform
                            in the force at t + dt              changes the box at end_of_step,
                                                                so the force at step s uses the
                                                                tilt of step s-1 (one-step lag)
==========================  ==================================  =================================
"""
from __future__ import annotations

import ctypes
import math
import os
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: Largest friction coefficient LAMMPS's gran/hooke/history accepts (its stand-in for mu = inf).
XMU_MAX = 1.0e4


def _venv_libmpi():
    return Path(sys.prefix) / "lib" / "libmpi.so.12"


def _probe():
    """(lammps class or None, reason string)."""
    lib = _venv_libmpi()
    try:
        if lib.exists():
            # the lammps wheel links against mpich's libmpi.so.12 shipped in <venv>/lib
            ctypes.CDLL(str(lib), mode=ctypes.RTLD_GLOBAL)
        from lammps import lammps  # noqa: F401
    except Exception as exc:  # ImportError or OSError from the shared library
        return None, (f"LAMMPS Python module not importable ({type(exc).__name__}: {exc}); "
                      f"install the extra: pip install -e '.[peer]'")
    try:
        lmp = lammps(cmdargs=["-log", "none", "-screen", "none", "-nocite"])
        ok = lmp.has_package("GRANULAR")
        lmp.close()
    except Exception as exc:
        return None, f"LAMMPS could not start ({type(exc).__name__}: {exc})"
    if not ok:
        return None, "this LAMMPS build lacks the GRANULAR package"
    return lammps, ""


_LAMMPS, LAMMPS_REASON = _probe()
LAMMPS_AVAILABLE = _LAMMPS is not None


def new_lammps(screen: bool = False):
    """A fresh serial LAMMPS instance (log off, screen off unless ``screen``)."""
    if _LAMMPS is None:
        raise ImportError(LAMMPS_REASON)
    args = ["-log", "none", "-nocite"]
    if not screen:
        args += ["-screen", "none"]
    return _LAMMPS(cmdargs=args)


# ----------------------------------------------------------------------------------------------
# model mapping
# ----------------------------------------------------------------------------------------------
def pair_style_args(model, packing):
    """``pair_style gran/hooke/history`` arguments ``kn kt gamma_n gamma_t xmu dampflag``.

    Raises
    ------
    ValueError
        If the model has no LAMMPS counterpart: Hertz normal law (LAMMPS's gran/hertz/history
        scales by sqrt(delta R_eff), not the thesis's sqrt(xi_N)), no projection (LAMMPS always
        projects), mu above 1e4, or contact dashpots with unequal masses (LAMMPS weights them
        by meff).
    """
    if model.normal != "hooke" or model.tangential != "linear":
        raise ValueError("only the Hooke normal law with the linear tangential spring coincides "
                         "with gran/hooke/history (gran/hertz/history scales by "
                         "sqrt(delta R_eff), the thesis by sqrt(xi_N))")
    if model.frictional and not model.projection:
        raise ValueError("gran/hooke/history always projects the shear history; "
                         "projection=False has no LAMMPS counterpart")
    if math.isfinite(model.mu) and model.mu > XMU_MAX:
        raise ValueError(f"mu must be <= {XMU_MAX} (LAMMPS limit) or inf, got {model.mu}")
    xmu = model.mu if math.isfinite(model.mu) else XMU_MAX
    g = 0.0
    if model.damping == "contact" and model.eta > 0:
        m = packing.mass
        if np.ptp(m) != 0.0:
            raise ValueError("contact dashpots map onto LAMMPS's meff-weighted damping only "
                             "when all masses are equal (use Packing(mass=const))")
        meff = 0.5 * m[0]
        g = model.eta / meff
    return [float(model.kn), float(model.kt), float(g), float(g), float(xmu), 1]


def _types(packing):
    """LAMMPS atom types 1, 2, ... by distinct (diameter, mass, inertia)."""
    key = np.stack([packing.diam, packing.mass, packing.inertia], axis=1)
    uniq, inv = np.unique(key, axis=0, return_inverse=True)
    return uniq, inv.reshape(-1).astype(int) + 1


def wrap_into_cell(q, L, offset):
    """Positions folded into LAMMPS's triclinic cell 0 <= y < L, xy y/L <= x < L + xy y/L
    (xy = offset): the Lees–Edwards image r - ky (offset, L) of each point, and ky.

    Under a shear rate that image moves with v - ky gamma_dot L (image velocity)."""
    x = q[:, 0].copy()
    y = q[:, 1].copy()
    ky = np.floor(y / L)
    y -= ky * L
    x -= ky * offset
    s = (x - offset * y / L) / L
    x -= np.floor(s) * L
    return np.stack([x, y], axis=1), ky.astype(np.int64)


def lattice_residual(a, b, L, offset):
    """a - b reduced by the Lees–Edwards lattice {(n L + k offset, k L)} to its minimum image."""
    d = np.asarray(a, float) - np.asarray(b, float)
    k = np.round(d[:, 1] / L)
    d[:, 1] -= k * L
    d[:, 0] -= k * offset
    d[:, 0] -= L * np.round(d[:, 0] / L)
    return d, k


def to_ours(q, x, v, omega, f, torque, diam, L, offset, gamma_dot=0.0):
    """LAMMPS per-atom data at one instant in our convention, matched to our unwrapped
    coordinates ``q`` at the same instant.

    Returns ``(dx, qdot, F)``: dx (N,2) the minimum-image difference of LAMMPS's position from
    ours on the Lees–Edwards lattice (zero when they agree), the generalized velocity
    (v^x - k gamma_dot L, v^y, d omega / 2) where k is the number of boxes LAMMPS's atom sits
    above ours (it is our image r + k (offset, L)), and the generalized force (f^x, f^y, 2 T / d).
    """
    d, k = lattice_residual(x, q[:, :2], L, offset)
    qdot = np.column_stack([v[:, 0] - k * gamma_dot * L, v[:, 1], 0.5 * diam * omega])
    F = np.column_stack([f, 2.0 * torque / diam])
    return d, qdot, F


# ----------------------------------------------------------------------------------------------
# LAMMPS run
# ----------------------------------------------------------------------------------------------
@dataclass
class LammpsState:
    """State read back from LAMMPS, ordered by atom id (= our index + 1).

    x (N,2) wrapped positions; image (N,2) image flags; v (N,2); omega (N,) omega_z;
    f (N,2); torque (N,) torque_z; xy tilt; step.
    """

    x: np.ndarray
    image: np.ndarray
    v: np.ndarray
    omega: np.ndarray
    f: np.ndarray
    torque: np.ndarray
    xy: float
    step: int

    def generalized_force(self, diam):
        """(F^x, F^y, F~^l = 2 T / d) in our convention."""
        return np.column_stack([self.f, 2.0 * self.torque / diam])

    def generalized_velocity(self, diam):
        """(v^x, v^y, qdot_l = d omega / 2) in our convention."""
        return np.column_stack([self.v, 0.5 * diam * self.omega])


class LammpsGranular:
    """A 2D packing in LAMMPS with pair gran/hooke/history and fix nve/sphere disc.

    Parameters
    ----------
    packing : Packing
        Coordinates, velocities, diameters, masses, inertias (I must be m d^2/8, a disc), box
        and strain.  The tangential history must be zero (LAMMPS starts with none).
    model : ContactModel
        Hooke + linear tangential spring with projection (see :func:`pair_style_args`).
    dt : float
        Time step [t0].
    gamma_dot : float
        Shear rate; > 0 adds ``fix deform 1 xy erate gamma_dot remap v``.
    skin : float
        Neighbor skin [d].
    dump_every : int
        If > 0, dump id x y ix iy vx vy omegaz fx fy tqz every so many steps (17 digits).
    sort : bool
        Let LAMMPS sort atoms spatially (for speed); readback is by id either way.
    thermo : bool
        Keep LAMMPS's default thermo output (benchmarks turn it off).
    """

    def __init__(self, packing, model, dt, *, gamma_dot=0.0, skin=0.3, dump_every=0,
                 sort=False, screen=False, workdir=None):
        if packing.contacts.xi.size and np.any(packing.contacts.xi != 0.0):
            raise ValueError("LAMMPS cannot be given a tangential history: start from xi_T = 0")
        if not np.allclose(packing.inertia, packing.mass * packing.diam**2 / 8.0,
                           rtol=1e-15, atol=0.0):
            raise ValueError("fix nve/sphere disc needs I = m d^2 / 8")
        self.n = packing.n
        self.L = packing.L
        self.diam = packing.diam.copy()
        self.dt = float(dt)
        self.gamma_dot = float(gamma_dot)
        self.dump_every = int(dump_every)
        self._tmp = tempfile.TemporaryDirectory(dir=workdir)
        self.dump_path = Path(self._tmp.name) / "traj.dump"
        lmp = new_lammps(screen)
        self.lmp = lmp
        L = packing.L
        xy = packing.offset
        triclinic = xy != 0.0 or self.gamma_dot != 0.0
        uniq, types = _types(packing)
        self.types = types
        cmds = [
            "units lj",
            "dimension 2",
            "atom_style sphere",
            "atom_modify map array" + ("" if sort else " sort 0 0.0"),
            "boundary p p p",
            "comm_modify vel yes",
            "newton off",
        ]
        if triclinic:
            cmds.append(f"region box prism 0 {L!r} 0 {L!r} -0.5 0.5 {xy!r} 0 0 units box")
        else:
            cmds.append(f"region box block 0 {L!r} 0 {L!r} -0.5 0.5 units box")
        cmds += [
            f"create_box {len(uniq)} box",
            f"neighbor {skin!r} bin",
            "neigh_modify delay 0 every 1 check yes",
            "pair_style gran/hooke/history " + " ".join(
                repr(a) for a in pair_style_args(model, packing)),
            "pair_coeff * *",
            f"timestep {self.dt!r}",
        ]
        lmp.commands_list(cmds)
        w, ky = wrap_into_cell(packing.q, L, xy)
        x3 = np.zeros((self.n, 3))
        x3[:, :2] = w
        ids = np.arange(1, self.n + 1)
        nadd = lmp.create_atoms(self.n, ids.tolist(), types.tolist(), x3.ravel().tolist())
        if nadd != self.n:
            raise RuntimeError(f"LAMMPS created {nadd} of {self.n} atoms")
        self._x0 = w
        self._q0 = packing.q[:, :2].copy()
        idx = self._order()
        rad = lmp.numpy.extract_atom("radius")
        rmass = lmp.numpy.extract_atom("rmass")
        v = lmp.numpy.extract_atom("v")
        om = lmp.numpy.extract_atom("omega")
        rad[idx] = 0.5 * packing.diam
        rmass[idx] = packing.mass
        # an atom placed ky boxes down is the image moving with v - ky gamma_dot L
        v[idx, 0] = packing.v[:, 0] - ky * self.gamma_dot * L
        v[idx, 1] = packing.v[:, 1]
        v[idx, 2] = 0.0
        om[idx, 0] = 0.0
        om[idx, 1] = 0.0
        om[idx, 2] = 2.0 * packing.v[:, 2] / packing.diam
        fixes = ["fix integ all nve/sphere disc"]
        if model.damping == "drag" and model.eta > 0:
            # F = -gamma v with gamma = eta m_type; T = -gamma omega with gamma = eta I_type
            fixes.append(f"fix visc all viscous 1.0 " + " ".join(
                f"scale {t + 1} {float(model.eta * uniq[t, 1])!r}" for t in range(len(uniq))))
            fixes.append(f"fix viscs all viscous/sphere 1.0 " + " ".join(
                f"scale {t + 1} {float(model.eta * uniq[t, 2])!r}" for t in range(len(uniq))))
        if self.gamma_dot != 0.0:
            fixes.append(f"fix shear all deform 1 xy erate {self.gamma_dot!r} remap v")
        fixes.append("fix twod all enforce2d")
        lmp.commands_list(fixes)
        if self.dump_every > 0:
            lmp.commands_list([
                f"dump traj all custom {self.dump_every} {self.dump_path} "
                "id x y ix iy vx vy omegaz fx fy tqz",
                "dump_modify traj sort id format float %.17g",
            ])
        lmp.commands_list([
            "compute plocal all pair/local p1 p2 cutoff radius",
            "compute ppairs all property/local patom1 patom2 cutoff radius",
            "thermo 0" if not screen else "thermo 100",
        ])
        self._ran = False

    # --- running ------------------------------------------------------------------------
    def run(self, nsteps):
        """``run nsteps`` (the first one with setup, later ones continue without it)."""
        nsteps = int(nsteps)
        if self._ran:
            # pre no would still recompute forces with the full-step velocity (setup_minimal);
            # tests therefore use one run and the dump for trajectories.
            self.lmp.command(f"run {nsteps} pre no post no")
        else:
            self.lmp.command(f"run {nsteps} post no")
        self._ran = True

    def _order(self):
        ids = self.lmp.numpy.extract_atom("id")
        idx = np.empty(self.n, dtype=np.int64)
        idx[ids[: self.n] - 1] = np.arange(self.n)
        return idx

    # --- reading back -------------------------------------------------------------------
    def state(self) -> LammpsState:
        lmp = self.lmp
        idx = self._order()
        x = lmp.numpy.extract_atom("x")[idx, :2].copy()
        v = lmp.numpy.extract_atom("v")[idx, :2].copy()
        f = lmp.numpy.extract_atom("f")[idx, :2].copy()
        om = lmp.numpy.extract_atom("omega")[idx, 2].copy()
        tq = lmp.numpy.extract_atom("torque")[idx, 2].copy()
        img = lmp.numpy.extract_atom("image")[: self.n][idx]
        img = np.asarray(img, dtype=np.int64)
        # imageint packs x, y, z image flags in 10-bit fields around IMGMAX = 512
        ix = (img & 1023) - 512
        iy = ((img >> 10) & 1023) - 512
        xy = lmp.extract_box()[2]
        step = int(lmp.get_thermo("step"))
        return LammpsState(x, np.stack([ix, iy], axis=1), v, om, f, tq, float(xy), step)

    def contact_forces(self):
        """Per-contact tangential forces from pair->single() at the current state.

        Returns ``(i, j, ft)`` with i < j (0-based) and ft (P,2) the tangential force on i from
        j, ``-(kt shear + meff gamma_t vtr)`` with the current (full-step) velocities and the
        Coulomb cap, for the pairs LAMMPS lists within r_i + r_j.

        Call it after reading :meth:`state`: it first runs ``run 0 post no`` so that the ghost
        atoms carry the full-step velocities (after a run they still hold the half-step ones
        communicated before the force), and that setup recomputes ``f`` with the full-step
        velocities (history unchanged except a re-applied slip cap).
        """
        from lammps import LMP_STYLE_LOCAL, LMP_TYPE_ARRAY
        lmp = self.lmp
        lmp.command("run 0 post no")
        a = lmp.numpy.extract_compute("plocal", LMP_STYLE_LOCAL, LMP_TYPE_ARRAY)
        b = lmp.numpy.extract_compute("ppairs", LMP_STYLE_LOCAL, LMP_TYPE_ARRAY)
        if a is None or b is None or len(a) == 0:
            return np.zeros(0, int), np.zeros(0, int), np.zeros((0, 2))
        a = np.array(a, dtype=float).reshape(-1, 2)
        b = np.array(b, dtype=float).reshape(-1, 2).astype(np.int64) - 1
        i, j = b[:, 0], b[:, 1]
        ft = a.copy()
        swap = i > j
        ft[swap] *= -1.0
        ii = np.where(swap, j, i)
        jj = np.where(swap, i, j)
        o = np.lexsort((jj, ii))
        return ii[o], jj[o], ft[o]

    def trajectory(self):
        """Parse the dump: dict of arrays over frames (step, x, image, v, omega, f, torque, xy)."""
        if self.dump_every <= 0:
            raise ValueError("no dump requested (dump_every = 0)")
        return read_dump(self.dump_path, self.n)

    def close(self):
        if self.lmp is not None:
            self.lmp.close()
            self.lmp = None
        self._tmp.cleanup()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def read_dump(path, n):
    """Frames of a ``dump custom id x y ix iy vx vy omegaz fx fy tqz`` file (sorted by id)."""
    steps, xys, frames = [], [], []
    with open(path) as fh:
        lines = fh.read().split("\n")
    k = 0
    while k < len(lines):
        if lines[k].startswith("ITEM: TIMESTEP"):
            steps.append(int(lines[k + 1]))
            k += 2
            continue
        if lines[k].startswith("ITEM: BOX BOUNDS"):
            parts = lines[k + 1].split()
            xys.append(float(parts[2]) if "xy" in lines[k] else 0.0)
            k += 4
            continue
        if lines[k].startswith("ITEM: ATOMS"):
            block = np.array([ln.split() for ln in lines[k + 1:k + 1 + n]], dtype=float)
            frames.append(block)
            k += 1 + n
            continue
        k += 1
    arr = np.array(frames)
    return {
        "step": np.array(steps),
        "xy": np.array(xys),
        "x": arr[:, :, 1:3],
        "image": arr[:, :, 3:5].astype(np.int64),
        "v": arr[:, :, 5:7],
        "omega": arr[:, :, 7],
        "f": arr[:, :, 8:10],
        "torque": arr[:, :, 10],
    }


# ----------------------------------------------------------------------------------------------
# our side of the comparison
# ----------------------------------------------------------------------------------------------
def our_contact_forces(packing, model, gamma_dot=0.0):
    """Per-contact tangential force on i from j (i < j), the same expression LAMMPS's single()
    evaluates: -(k_T xi_T + eta v_T) with the packing's current velocities, capped at
    mu |k_N xi_N - eta v_N| (Eq. 2.13), for the pairs our kernel holds as touching."""
    from thesis_repro.kernel.geometry import pair_separation
    i, j, xi = packing.contacts.touching()
    q, v, d = packing.q, packing.v, packing.diam
    rx, ry, k = pair_separation(q, i, j, packing.L, packing.gamma)
    r = np.hypot(rx, ry)
    nx, ny = rx / r, ry / r
    ux, uy = ny, -nx
    kt = model.kt
    eta = model.eta if model.damping == "contact" else 0.0
    vx = v[i, 0] - v[j, 0] - k * gamma_dot * packing.L     # image of j moves with k gamma_dot L
    vy = v[i, 1] - v[j, 1]
    vn = vx * nx + vy * ny
    vl = v[i, 2] + v[j, 2]
    vtx = vx - vn * nx + ux * vl
    vty = vy - vn * ny + uy * vl
    ft = np.stack([-kt * xi[:, 0] - eta * vtx, -kt * xi[:, 1] - eta * vty], axis=1)
    if math.isfinite(model.mu):
        fn = np.abs(model.kn * (0.5 * (d[i] + d[j]) - r) - eta * vn)
        mag = np.hypot(ft[:, 0], ft[:, 1])
        s = np.where(mag > model.mu * fn, model.mu * fn / np.where(mag > 0, mag, 1.0), 1.0)
        ft *= s[:, None]
    touching = r < 0.5 * (d[i] + d[j])
    return i[touching], j[touching], ft[touching]


def final_force(packing, model, dt, *, gamma_dot=0.0, iterations=50):
    """Generalized force of the last velocity-Verlet step, F(q_n, xi_n, Q_n), from the state
    after the step.  Q_n = v_n - dt F / (2 M) is found by fixed-point iteration (a contraction
    with factor ~ dt eta / m), then F = evaluate_forces(q_n, xi_n, v = Q_n, dq = 0) — the stored
    history already contains the last increment, and re-evaluating it with dq = 0 reproduces
    the force of the step (projection is idempotent, the slip rescale reproduces the cap)."""
    from thesis_repro import evaluate_forces
    gm = packing.gmass
    F, _ = evaluate_forces(packing, model, v=packing.v, update=False, gamma_dot=gamma_dot)
    if not model.velocity_dependent:
        return F
    for _ in range(iterations):
        Q = packing.v - 0.5 * dt * F / gm
        Fn, _ = evaluate_forces(packing, model, v=Q, update=False, gamma_dot=gamma_dot)
        done = np.array_equal(Fn, F)
        F = Fn
        if done:
            break
    return F


def perturbed_packing(base, *, dx, dv, seed=5, equal_mass=False):
    """Copy of ``base`` with Gaussian position kicks (std ``dx``) and generalized velocities
    (std ``dv``; rotations included).  ``equal_mass`` sets m_i = 1, I_i = d_i^2/8 (discs), the
    case where our absolute dashpot eta maps onto LAMMPS's meff-weighted one exactly."""
    from thesis_repro.kernel.neighbors import Contacts
    from thesis_repro.kernel.packing import Packing
    rng = np.random.default_rng(seed)
    q = base.q.copy()
    q[:, :2] += dx * rng.standard_normal((base.n, 2))
    v = dv * rng.standard_normal((base.n, 3))
    if equal_mass:
        mass = np.ones(base.n)
    else:
        mass = base.mass.copy()
    inertia = mass * base.diam**2 / 8.0
    return Packing(q, v, base.diam.copy(), mass, inertia, base.L, base.gamma, Contacts())


# ----------------------------------------------------------------------------------------------
# side-by-side runs
# ----------------------------------------------------------------------------------------------
def _rel(a, b):
    """max |a - b| / max |b| (the agreement measure of the peer tests)."""
    scale = float(np.max(np.abs(b))) if np.size(b) else 0.0
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b)))) / scale if scale > 0 else 0.0


def compare_runs(packing, model, dt, nsteps, *, gamma_dot=0.0):
    """Run ``packing`` for ``nsteps`` velocity-Verlet steps in thesis_repro and in LAMMPS and
    return the relative disagreements (max |ours - LAMMPS| / max |ours|) of

    ``x``      positions over all steps (LAMMPS's matched on the Lees–Edwards lattice),
               relative to max(max |q(t) - q(0)|, 1e-4 L),
    ``v``      translational velocities over all steps,
    ``omega``  angular velocities over all steps (omega = 2 qdot_l / d),
    ``F0``     generalized forces (F^x, F^y, 2T/d) of the first evaluation (LAMMPS setup),
    ``F``      generalized forces of the last step,
    ``ft``     per-contact tangential forces at the end (pair->single() versus
               :func:`our_contact_forces`; inf if the contact sets differ).

    Also ``contacts`` (number compared) and ``builds`` (our neighbor-list builds).
    The packing is not modified.
    """
    from thesis_repro import evaluate_forces, velocity_verlet
    s = packing.copy()
    lm = LammpsGranular(s, model, dt, gamma_dot=gamma_dot, dump_every=1)
    try:
        lm.run(nsteps)
        tj = lm.trajectory()
        i, j, ft = lm.contact_forces()
    finally:
        lm.close()
    ours = s.copy()
    F0, _ = evaluate_forces(ours.copy(), model, gamma_dot=gamma_dot)
    traj = velocity_verlet(ours, model, dt, nsteps, record_every=1, gamma_dot=gamma_dot)
    L = s.L
    dx = np.empty((nsteps, s.n, 2))
    qd = np.empty((nsteps, s.n, 3))
    for t in range(nsteps):
        off = s.offset + gamma_dot * L * dt * (t + 1)
        dx[t], qd[t], _ = to_ours(traj[t, 0], tj["x"][t + 1], tj["v"][t + 1], tj["omega"][t + 1],
                                  tj["f"][t + 1], tj["torque"][t + 1], s.diam, L, off, gamma_dot)
    _, _, G0 = to_ours(s.q, tj["x"][0], tj["v"][0], tj["omega"][0], tj["f"][0], tj["torque"][0],
                       s.diam, L, s.offset, gamma_dot)
    G = np.column_stack([tj["f"][-1], 2.0 * tj["torque"][-1] / s.diam])
    F = final_force(ours, model, dt, gamma_dot=gamma_dot)
    oi, oj, oft = our_contact_forces(ours, model, gamma_dot)
    disp = traj[:, 0, :, :2] - s.q[:, :2]
    om_ours = 2.0 * traj[:, 1, :, 2] / s.diam
    om_lmp = 2.0 * qd[..., 2] / s.diam
    same = np.array_equal(i, oi) and np.array_equal(j, oj)
    # a displacement is resolved only down to the round-off of the coordinates, eps L; below
    # 1e-4 L that floor would exceed 1e-10 of it, so the denominator is at least 1e-4 L
    xscale = max(float(np.max(np.abs(disp))), 1e-4 * L)
    return {
        "x": float(np.max(np.abs(dx))) / xscale,
        "v": _rel(qd[..., :2], traj[:, 1, :, :2]),
        "omega": _rel(om_lmp, om_ours),
        "F0": _rel(G0, F0),
        "F": _rel(G, F),
        "ft": _rel(ft, oft) if same else math.inf,
        "contacts": int(len(oi)),
        "builds": int(ours.contacts.nbuild),
    }
