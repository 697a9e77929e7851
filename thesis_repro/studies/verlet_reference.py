"""Reference systems of Chapter 2 (Sec. 2.4.1): known continuous solutions and their Verlet runs.

The accuracy of the velocity-Verlet scheme of Eqs. (2.42)–(2.44) is measured
(:mod:`thesis_repro.studies.verlet_accuracy`) on systems whose continuous solution is known exactly or to
~1e-13:

* :class:`Oscillator` — one degree of freedom, f = -omega^2 x - gamma v, exact solution
  (``gamma = 0``: conservative; ``gamma > 0``: velocity-proportional damping = drag).  The scheme
  is run by :func:`verlet_1dof`, a literal transcription of Eqs. (2.42)–(2.44).
* :class:`TwoDiskContact` — two disks in contact in a large periodic box, integrated by the
  package's own kernel (:func:`thesis_repro.velocity_verlet`), for any :class:`ContactModel`
  (Hertz normal only; Hertz + Hertz-scaled tangential spring with or without contact dashpots;
  Hooke + linear tangential spring + drag).  The reference is the continuous ODE system for
  (q, q-dot, xi_T) written independently of the kernel (:meth:`TwoDiskContact.continuous_force`,
  :meth:`TwoDiskContact.rhs`) and solved with ``scipy.integrate.solve_ivp`` (DOP853,
  rtol = atol = 1e-13).  The tangential history obeys

  - with projection (Eq. 3.9, the thesis's model): d xi_T/dt = v_T - (xi_T . dn/dt) n, which keeps
    xi_T on the tangent line (in 2D: xi_T = s u with ds/dt = v_T . u, i.e. xi_T rotates with the
    contact);
  - without projection: d xi_T/dt = v_T,

  the continuum limits of the kernel's increment rule (see :mod:`thesis_repro.kernel.forces`).

:func:`standard_systems` returns the systems of the chapter by name and
:func:`central_impact_system` the control with a non-rotating normal.

Units: lengths in the large diameter d, times in t0, masses m_i = d_i^2 (SPEC §1); forces per
unit mass (generalized accelerations f~) in [d / t0^2].
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from thesis_repro.kernel.integrate import evaluate_forces, velocity_verlet
from thesis_repro.kernel.model import ContactModel
from thesis_repro.kernel.neighbors import Contacts
from thesis_repro.kernel.packing import Packing

__all__ = ["REF_RTOL", "REF_ATOL", "State", "Oscillator", "verlet_1dof",
           "default_two_disk_state", "TwoDiskContact", "kernel_step", "central_impact_system",
           "standard_systems"]

#: relative tolerance of the solve_ivp (DOP853) reference; must stay above 100 eps (scipy's limit)
REF_RTOL = 1e-13
#: absolute tolerance of the solve_ivp reference [d, d/t0]
REF_ATOL = 1e-13


@dataclass
class State:
    """Generalized state (q, q-dot, xi_T).

    Attributes
    ----------
    q : ndarray
        Generalized coordinates [d] (shape (1,) for :class:`Oscillator`, (2, 3) for
        :class:`TwoDiskContact`).
    qdot : ndarray
        Generalized velocities [d / t0], same shape as ``q``.
    xi : ndarray
        Tangential history xi_T of the contact [d], shape (2,), or shape (0,) when the system
        has none.
    """

    q: np.ndarray
    qdot: np.ndarray
    xi: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def copy(self) -> "State":
        """An independent copy (arrays copied).

        Returns
        -------
        State
        """
        return State(self.q.copy(), self.qdot.copy(), self.xi.copy())


@dataclass(frozen=True)
class Oscillator:
    """x'' = -omega^2 x - gamma x' (unit mass), with its exact solution.

    Parameters
    ----------
    omega : float
        Natural angular frequency [1/t0], > 0.
    gamma : float
        Damping rate of the velocity-proportional force [1/t0], 0 <= gamma < 2 omega
        (underdamped; gamma = 0 is the conservative harmonic oscillator).
    x0, v0 : float
        State at t = 0 [d], [d/t0].
    name : str
        Label used in tables and figures.
    """

    omega: float = 1.0
    gamma: float = 0.0
    x0: float = 1.0
    v0: float = 0.5
    name: str = "oscillator"

    def __post_init__(self):
        if not (math.isfinite(self.omega) and self.omega > 0):
            raise ValueError(f"omega must be finite and > 0, got {self.omega}")
        if not (math.isfinite(self.gamma) and 0 <= self.gamma < 2 * self.omega):
            raise ValueError(f"gamma must lie in [0, 2 omega) = [0, {2 * self.omega}), "
                             f"got {self.gamma}")
        if not (math.isfinite(self.x0) and math.isfinite(self.v0)):
            raise ValueError("x0 and v0 must be finite")

    has_history = False

    @property
    def velocity_dependent(self) -> bool:
        """True when the force depends on the velocity (gamma > 0)."""
        return self.gamma > 0

    def acceleration(self, state: State, v=None) -> np.ndarray:
        """f(x, v) = -omega^2 x - gamma v [d/t0^2] (v defaults to the state's velocity).

        Parameters
        ----------
        state : State
            Position x [d] and velocity [d/t0].
        v : ndarray, optional
            Velocity used instead of the state's [d/t0].

        Returns
        -------
        (1,) ndarray
            Acceleration [d/t0^2].
        """
        v = state.qdot if v is None else v
        return -self.omega ** 2 * state.q - self.gamma * v

    def reference(self, t: float) -> State:
        """Exact state at time t (any sign) [t0].

        Parameters
        ----------
        t : float
            Time [t0].

        Returns
        -------
        State
        """
        w, g = self.omega, self.gamma
        wd = math.sqrt(w * w - 0.25 * g * g)
        A = self.x0
        B = (self.v0 + 0.5 * g * self.x0) / wd
        e = math.exp(-0.5 * g * t)
        c, s = math.cos(wd * t), math.sin(wd * t)
        x = e * (A * c + B * s)
        v = e * ((-0.5 * g * A + wd * B) * c + (-0.5 * g * B - wd * A) * s)
        return State(np.array([x]), np.array([v]))

    def initial(self) -> State:
        """State at t = 0: x0 [d], v0 [d/t0].

        Returns
        -------
        State
        """
        return State(np.array([self.x0]), np.array([self.v0]))

    def fastest_rate(self) -> float:
        """Largest |eigenvalue| of the linear flow, = omega when underdamped [1/t0].

        Returns
        -------
        float
            [1/t0].
        """
        return float(np.abs(np.linalg.eigvals(
            np.array([[0.0, 1.0], [-self.omega ** 2, -self.gamma]]))).max())

    def integrate(self, state: State, dt: float, nsteps: int, acc0=None) -> State:
        """``nsteps`` steps of Eqs. (2.42)–(2.44) of length ``dt`` [t0] from ``state``
        (:func:`verlet_1dof`).

        Parameters
        ----------
        state : State
            Start state (not modified).
        dt : float
            Time step [t0].
        nsteps : int
            Number of steps.
        acc0 : ndarray, optional
            First-step acceleration [d/t0^2]; default the fresh f(x, v).

        Returns
        -------
        State
        """
        return verlet_1dof(self, state, dt, nsteps, acc0=acc0)


def verlet_1dof(osc: Oscillator, state: State, dt: float, nsteps: int, *, acc0=None) -> State:
    """Velocity Verlet of Eqs. (2.42)–(2.44) for an :class:`Oscillator`.

    Parameters
    ----------
    osc : Oscillator
        The force law f(x, v) = -omega^2 x - gamma v [d/t0^2].
    state : State
        Start (not modified).
    dt : float
        Time step [t0], > 0.
    nsteps : int
        Number of steps, >= 0.
    acc0 : ndarray, optional
        Acceleration used at the first step, f(q(t), Q(t - dt)) of Eq. (2.33) [d/t0^2]; default
        the fresh f(q(t), q-dot(t)).

    Returns
    -------
    State after ``nsteps`` steps.
    """
    dt = float(dt)
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be finite and > 0, got {dt}")
    if nsteps < 0:
        raise ValueError(f"nsteps must be >= 0, got {nsteps}")
    x = state.q.copy()
    v = state.qdot.copy()
    a = osc.acceleration(state) if acc0 is None else np.array(acc0, dtype=float)
    w2, g = osc.omega ** 2, osc.gamma
    for _ in range(int(nsteps)):
        Q = v + 0.5 * dt * a                 # Eq. (2.43)
        x = x + dt * Q                       # Eq. (2.42): x + dt v + dt^2 a / 2
        a = -w2 * x - g * Q                  # f(q(t + dt), Q(t)), Eq. (2.32)
        v = Q + 0.5 * dt * a                 # Eq. (2.44)
    return State(x, v)


def default_two_disk_state(overlap: float = 0.04, angle: float = math.pi / 6) -> tuple:
    """Oblique impact with spin used by the chapter (large disk d = 1 and small d = 1/1.4).

    Centers at -/+ r n/2 with n = (cos angle, sin angle) and r = (d_0 + d_1)/2 - overlap;
    velocities (x, y, l-dot) = (-0.15, 0.25, 0.2) and (0.2, -0.1, -0.3) [d/t0] (approaching
    along n, fast tangential sliding so that n rotates, spins); xi_T = 0.01 u, u = (n_y, -n_x).

    Parameters
    ----------
    overlap : float
        Initial overlap xi_N = (d_0 + d_1)/2 - r [d].
    angle : float
        Direction of the contact normal n [rad].

    Returns
    -------
    diam (2,) [d], q0 (2, 3) [d], v0 (2, 3) [d/t0], xi0 (2,) [d]
    """
    diam = np.array([1.0, 1.0 / 1.4])
    n = np.array([math.cos(angle), math.sin(angle)])
    r = 0.5 * diam.sum() - overlap
    q0 = np.zeros((2, 3))
    q0[0, :2] = 0.5 * r * n
    q0[1, :2] = -0.5 * r * n
    v0 = np.array([[-0.15, 0.25, 0.2], [0.2, -0.1, -0.3]])
    xi0 = 0.01 * np.array([n[1], -n[0]])
    return diam, q0, v0, xi0


class TwoDiskContact:
    """Two disks in contact in a periodic box large enough that no image interacts.

    The numerical solution is produced by the package's kernel (:func:`velocity_verlet`, or
    one step of Eqs. (2.42)–(2.44) assembled from :func:`evaluate_forces` when the first-step
    force is prescribed); the reference by ``solve_ivp`` of :meth:`rhs`.

    Parameters
    ----------
    model : ContactModel
        Force law (any combination without Coulomb slip).
    q0, v0 : array (2, 3)
        Generalized coordinates (x, y, l) [d] and velocities [d/t0] at t = 0; the disks must
        overlap.
    xi0 : array (2,), optional
        Tangential history at t = 0 [d] (frictional models; must be tangent, xi0 . n = 0, when
        the model projects).  Default zero.
    diam : array (2,)
        Diameters [d]; masses m_i = d_i^2, I_i = m_i d_i^2 / 8 (SPEC §1).
    L : float
        Box side [d]; must exceed 2 max(d) (minimum-image convention of ``Contacts``).
    name : str
        Label.
    """

    def __init__(self, model: ContactModel, q0, v0, xi0=None, diam=(1.0, 1.0 / 1.4), *,
                 L: float = 10.0, name: str = "two-disk"):
        if not isinstance(model, ContactModel):
            raise ValueError(f"model must be a ContactModel, got {type(model).__name__}")
        if math.isfinite(model.mu):
            raise ValueError("model.mu must be inf: Coulomb slip makes the force non-smooth "
                             "and the order of the scheme undefined")
        self.model = model
        self.name = name
        self.diam = np.asarray(diam, dtype=float)
        if self.diam.shape != (2,) or np.any(self.diam <= 0):
            raise ValueError("diam must be two positive diameters")
        self.L = float(L)
        if not (self.L > 2 * self.diam.max()):
            raise ValueError(f"L must exceed 2 max(diam) = {2 * self.diam.max()}, got {L}")
        self.mass = self.diam ** 2
        self.inertia = self.mass * self.diam ** 2 / 8.0
        self.gmass = np.column_stack([self.mass, self.mass, 4.0 * self.inertia / self.diam ** 2])
        q0 = np.array(q0, dtype=float)
        v0 = np.array(v0, dtype=float)
        if q0.shape != (2, 3) or v0.shape != (2, 3):
            raise ValueError(f"q0 and v0 must have shape (2, 3), got {q0.shape}, {v0.shape}")
        if not (np.all(np.isfinite(q0)) and np.all(np.isfinite(v0))):
            raise ValueError("q0 and v0 must be finite")
        self.has_history = model.frictional
        xi0 = np.zeros(2) if xi0 is None else np.array(xi0, dtype=float)
        if xi0.shape != (2,):
            raise ValueError(f"xi0 must have shape (2,), got {xi0.shape}")
        if not self.has_history:
            xi0 = np.zeros(0)
        self.state0 = State(q0, v0, xi0)
        g = self._geometry(q0)
        if g["xn"] <= 0:
            raise ValueError(f"the disks must overlap at t = 0 (overlap {g['xn']:.3g})")
        if self.has_history and model.projection and abs(xi0 @ g["n"]) > 1e-14:
            raise ValueError("xi0 must be tangent (xi0 . n = 0) when the model projects")
        self._check_against_kernel()

    @property
    def velocity_dependent(self) -> bool:
        """True when the model has dashpots or drag (forces depend on q-dot)."""
        return self.model.velocity_dependent

    def initial(self) -> State:
        """A copy of the state at t = 0.

        Returns
        -------
        State
        """
        return self.state0.copy()

    # --- independent implementation of the continuous force law --------------------------
    def _geometry(self, q):
        r = q[0, :2] - q[1, :2]
        dist = math.hypot(r[0], r[1])
        n = r / dist
        return {"r": dist, "n": n, "u": np.array([n[1], -n[0]]),
                "xn": 0.5 * self.diam.sum() - dist}

    def continuous_force(self, q, qdot, xi) -> np.ndarray:
        """Generalized force (F^x, F^y, 2T/d) on both disks, Eqs. (3.5), (3.7)-(3.8), (4.4)-(4.9).

        Written independently of the numba kernel (numpy, one pair, no images).

        Parameters
        ----------
        q, qdot : array (2, 3)
            [d], [d/t0].
        xi : array (2,) or (0,)
            Tangential history [d].

        Returns
        -------
        ndarray (2, 3) [k_N d^{3/2} (Hertz) or k_N d (Hooke)].
        """
        m = self.model
        kn, kt, _, eta = m.params()
        g = self._geometry(q)
        n, u, xn = g["n"], g["u"], g["xn"]
        F = np.zeros((2, 3))
        if xn > 0:
            fn = kn * xn ** 1.5 if m.normal == "hertz" else kn * xn
            f = fn * n
            vrel = qdot[0, :2] - qdot[1, :2]
            vn = vrel @ n
            dash = m.damping == "contact" and eta > 0
            if dash:
                f = f - eta * vn * n
            if m.frictional:
                kte = kt * math.sqrt(xn) if m.tangential == "hertz" else kt
                ft = -kte * xi
                if dash:
                    vt = vrel - vn * n + u * (qdot[0, 2] + qdot[1, 2])
                    ft = ft - eta * vt
                f = f + ft
                F[0, 2] = F[1, 2] = ft @ u          # 2 T_ij / d_i = f_T . u (Eq. 3.5)
            F[0, :2] = f
            F[1, :2] = -f
        if m.damping == "drag" and eta > 0:
            F -= eta * self.gmass * qdot
        return F

    def rhs(self, t, y):
        """Right-hand side of the continuous ODE for y = (q (6), q-dot (6), xi_T (2 or 0)).

        d q/dt = q-dot, d q-dot/dt = F / M (:meth:`continuous_force`, generalized masses
        (m, m, 4 I / d^2)), d xi_T / dt = v_T - (xi_T . dn/dt) n with projection (Eq. 3.9), v_T
        without (module docstring).

        Parameters
        ----------
        t : float
            Time [t0] (the system is autonomous; unused).
        y : ndarray (12,) or (14,)
            Packed state [d, d/t0, d].

        Returns
        -------
        ndarray, same shape as ``y``: dy/dt [d/t0, d/t0^2, d/t0].
        """
        q = y[:6].reshape(2, 3)
        qd = y[6:12].reshape(2, 3)
        xi = y[12:]
        F = self.continuous_force(q, qd, xi)
        out = np.empty_like(y)
        out[:6] = qd.ravel()
        out[6:12] = (F / self.gmass).ravel()
        if self.has_history:
            g = self._geometry(q)
            n, u = g["n"], g["u"]
            vrel = qd[0, :2] - qd[1, :2]
            vn = vrel @ n
            vt = vrel - vn * n + u * (qd[0, 2] + qd[1, 2])
            dxi = vt
            if self.model.projection:
                ndot = (vrel - vn * n) / g["r"]
                dxi = vt - (xi @ ndot) * n
            out[12:] = dxi
        return out

    def fastest_rate(self, h: float = 1e-7) -> float:
        """Largest |eigenvalue| of the Jacobian of :meth:`rhs` at t = 0 [1/t0].

        Central differences with step ``h``; sets the asymptotic regime dt << 1 / rate.

        Parameters
        ----------
        h : float
            Absolute step on every component of y [d for q and xi_T, d/t0 for q-dot].

        Returns
        -------
        float
            [1/t0].
        """
        y0 = self._pack(self.state0)
        J = np.empty((y0.size, y0.size))
        for k in range(y0.size):
            e = np.zeros(y0.size)
            e[k] = h
            J[:, k] = (self.rhs(0.0, y0 + e) - self.rhs(0.0, y0 - e)) / (2 * h)
        return float(np.abs(np.linalg.eigvals(J)).max())

    def _pack(self, s: State) -> np.ndarray:
        return np.concatenate([s.q.ravel(), s.qdot.ravel(), s.xi.ravel()])

    def _unpack(self, y) -> State:
        return State(y[:6].reshape(2, 3).copy(), y[6:12].reshape(2, 3).copy(), y[12:].copy())

    def reference(self, t: float, *, rtol: float = REF_RTOL, atol: float = REF_ATOL,
                  check_contact: bool = True) -> State:
        """State at time t (either sign) [t0] from solve_ivp (DOP853) of :meth:`rhs`.

        Parameters
        ----------
        t : float
            Time [t0].
        rtol, atol : float
            solve_ivp tolerances: relative [dimensionless] and absolute [units of each component:
            d, d/t0].
        check_contact : bool
            Refuse a trajectory on which the contact opens.

        Returns
        -------
        State

        Raises
        ------
        ValueError
            If the contact opens between 0 and t (the force is not smooth there).
        RuntimeError
            If solve_ivp fails.
        """
        from scipy.integrate import solve_ivp
        t = float(t)
        y0 = self._pack(self.state0)
        if t == 0.0:
            return self._unpack(y0)
        sol = solve_ivp(self.rhs, (0.0, t), y0, method="DOP853", rtol=rtol, atol=atol,
                        dense_output=check_contact)
        if not sol.success:
            raise RuntimeError(f"solve_ivp failed: {sol.message}")
        if check_contact:
            ts = np.linspace(0.0, t, 101)
            ys = sol.sol(ts)
            for k in range(ts.size):
                if self._geometry(ys[:6, k].reshape(2, 3))["xn"] <= 0:
                    raise ValueError(f"the contact opens near t = {ts[k]:.3g}; use a shorter "
                                     "time or a larger overlap")
        return self._unpack(sol.y[:, -1])

    # --- kernel side --------------------------------------------------------------------
    def packing(self, s: State) -> Packing:
        """A 2-grain :class:`Packing` holding state ``s`` (history written into its contacts).

        Parameters
        ----------
        s : State
            The state.

        Returns
        -------
        Packing
        """
        p = Packing(s.q.copy(), s.qdot.copy(), self.diam.copy(), self.mass.copy(),
                    self.inertia.copy(), self.L, 0.0, Contacts())
        p.ensure_contacts()
        c = p.contacts
        if c.pi.shape[0] != 1:
            raise RuntimeError(f"expected one candidate pair, found {c.pi.shape[0]}")
        if self.has_history:
            c.xi[0] = s.xi
            c.touch[0] = 1
        return p

    def _state_of(self, p: Packing) -> State:
        xi = p.contacts.xi[0].copy() if self.has_history else np.zeros(0)
        return State(p.q.copy(), p.v.copy(), xi)

    def acceleration(self, s: State, v=None) -> np.ndarray:
        """Kernel's generalized acceleration F~/M [d/t0^2], shape (2, 3), at (q, xi_T) of ``s``
        with velocity ``v`` [d/t0] (default the state's q-dot).

        Parameters
        ----------
        s : State
            Positions [d] and tangential history [d].
        v : (2, 3) ndarray, optional
            Generalized velocities [d/t0].

        Returns
        -------
        (2, 3) ndarray
            [d/t0^2].
        """
        p = self.packing(s)
        F, _ = evaluate_forces(p, self.model, update=False, v=s.qdot if v is None else v)
        return F / self.gmass

    def integrate(self, s: State, dt: float, nsteps: int, acc0=None) -> State:
        """Advance ``s`` (not modified) by ``nsteps`` steps of length ``dt`` [t0] with the kernel.

        ``acc0 is None``: :func:`velocity_verlet` (its first force is f(q, q-dot)).
        Otherwise one step of Eqs. (2.42)–(2.44) with the first-step acceleration ``acc0``
        [d/t0^2], assembled from :func:`evaluate_forces` exactly as the kernel's loop does
        (:func:`kernel_step`).

        Parameters
        ----------
        s : State
            Start state (not modified).
        dt : float
            Time step [t0].
        nsteps : int
            Number of steps.
        acc0 : (2, 3) ndarray, optional
            First-step acceleration [d/t0^2].

        Returns
        -------
        State after the steps.
        """
        p = self.packing(s)
        if acc0 is None:
            velocity_verlet(p, self.model, dt, int(nsteps))
            return self._state_of(p)
        if nsteps != 1:
            raise ValueError("a prescribed first-step acceleration is supported for nsteps = 1")
        return self._state_of(kernel_step(p, self.model, dt, acc0))

    def _check_against_kernel(self):
        s = self.state0
        F, _ = evaluate_forces(self.packing(s), self.model, update=False, v=s.qdot)
        Fc = self.continuous_force(s.q, s.qdot, s.xi)
        if not np.allclose(F, Fc, rtol=1e-12, atol=1e-15):
            raise RuntimeError(f"independent force law disagrees with the kernel: {F} vs {Fc}")


def kernel_step(p: Packing, model: ContactModel, dt: float, acc0) -> Packing:
    """One step of Eqs. (2.42)–(2.44) on ``p`` (in place) with first-step acceleration ``acc0``.

    Same arithmetic as the loop of :func:`velocity_verlet`: Q = v + dt acc0 / 2,
    dq = dt Q, q += dq, F = kernel(q, Q, dq) storing the history, v = Q + dt F / (2 M).

    Parameters
    ----------
    p : Packing
        State at t (advanced in place to t + dt, contact histories included).
    model : ContactModel
        Force law.
    dt : float
        Time step [t0], > 0.
    acc0 : ndarray (N, 3)
        f~(q(t), Q(t - dt)) [d/t0^2] (Eq. 2.33).

    Returns
    -------
    Packing
        ``p``.
    """
    acc0 = np.asarray(acc0, dtype=float)
    if acc0.shape != p.q.shape:
        raise ValueError(f"acc0 must have shape {p.q.shape}, got {acc0.shape}")
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be finite and > 0, got {dt}")
    gm = p.gmass
    Q = p.v + 0.5 * dt * acc0
    dq = dt * Q
    p.q += dq
    p.ensure_contacts()
    F, _ = evaluate_forces(p, model, update=True, v=Q, dq=dq)
    p.v[:] = Q + 0.5 * dt * (F / gm)
    return p


def central_impact_system(model: ContactModel, name: str = "central_impact") -> TwoDiskContact:
    """Control for the history update: central approach with spins, so dn/dt = 0 at t = 0.

    Same disks, overlap and xi_T(0) as :func:`default_two_disk_state` with n = (1, 0) and
    velocities (x, y, l-dot) = (-0.1, 0, 0.2), (0.1, 0, 0.3) [d/t0]: the tangential relative
    velocity comes from the spins only and the normal starts without rotating, so the
    O(dt^2) term of the local xi_T error (proportional to dn/dt) vanishes at t = 0 and the
    derivation predicts a local xi_T error O(dt^3).

    Parameters
    ----------
    model : ContactModel
        A frictional force law without Coulomb slip.
    name : str
        Label.

    Returns
    -------
    TwoDiskContact
    """
    diam, q0, _, xi0 = default_two_disk_state(angle=0.0)
    v0 = np.array([[-0.1, 0.0, 0.2], [0.1, 0.0, 0.3]])
    return TwoDiskContact(model, q0, v0, xi0, diam, name=name)


def standard_systems(include_variants: bool = True) -> dict:
    """The systems of Chapter 2, by name.

    ``harmonic``            1-dof, omega = 1, gamma = 0 (conservative, exact).
    ``damped``              1-dof, omega = 1, gamma = 0.5 (velocity-proportional drag, exact).
    ``hertz_normal``        two disks, Hertz normal force only (conservative, solve_ivp ref.).
    ``hertz_tangential``    two disks, Hertz + Hertz-scaled tangential spring k_T = k_N with
                            projection, no dissipation (history, no velocity dependence).
    ``hertz_dashpot``       two disks, Chapter 3 model ``thesis_hertz(1)``: Hertz + tangential
                            spring + contact dashpots eta = 1.
    ``hooke_drag``          two disks, Chapter 4 model ``thesis_harmonic(1)``: Hooke + linear
                            tangential spring + drag eta = 1.
    ``hertz_dashpot_noproj`` (variant) as ``hertz_dashpot`` without the projection of xi_T.

    All two-disk systems start from :func:`default_two_disk_state`.

    Parameters
    ----------
    include_variants : bool
        Include ``hertz_dashpot_noproj`` (paper scale).

    Returns
    -------
    dict name -> Oscillator or TwoDiskContact
    """
    diam, q0, v0, xi0 = default_two_disk_state()
    models = {
        "hertz_normal": ContactModel(normal="hertz"),
        "hertz_tangential": ContactModel(normal="hertz", kt=1.0),
        "hertz_dashpot": ContactModel(normal="hertz", kt=1.0, damping="contact", eta=1.0),
        "hooke_drag": ContactModel(normal="hooke", kt=1.0, damping="drag", eta=1.0),
    }
    if include_variants:
        models["hertz_dashpot_noproj"] = ContactModel(normal="hertz", kt=1.0, projection=False,
                                                      damping="contact", eta=1.0)
    out = {"harmonic": Oscillator(1.0, 0.0, name="harmonic"),
           "damped": Oscillator(1.0, 0.5, name="damped")}
    for name, m in models.items():
        out[name] = TwoDiskContact(m, q0, v0, xi0, diam, name=name)
    return out
