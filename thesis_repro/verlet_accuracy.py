"""Accuracy of the velocity-Verlet scheme of Eqs. (2.42)–(2.44) versus the time step (Sec. 2.4.1).

The thesis (Sec. 2.4.1) argues from Taylor expansions that the scheme is "second-order for q and
first-order for q-dot" when the force depends on the velocity.  This module *measures* what the
scheme does on systems whose continuous solution is known exactly or to ~1e-13:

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

  the continuum limits of the kernel's increment rule (see :mod:`thesis_repro.forces`).

Error definitions (all errors are max-norms over components; q in [d], q-dot in [d/t0],
xi_T in [d]):

* **local (one-step) error**: one step of length dt started from the exact state at t = 0,
  compared with the exact state at t = dt.  The scheme's force at the start of a step is
  f(q(t), Q(t - dt)) (Eq. 2.33), which needs the previous step.  Two conventions are measured:

  - ``"fresh"``: the force at t is f(q(t), q-dot(t)) — what :func:`thesis_repro.velocity_verlet`
    does at its first step;
  - ``"scheme"``: the force at t is f(q(t), Q(t - dt)) with
    Q(t - dt) = q-dot(t - dt) + dt f(q(t - dt), q-dot(t - dt)) / 2 built from the exact state at
    t - dt (Eqs. 2.33–2.35 truncated after one level; a deeper recursion changes Q(t - dt) by
    O(dt^2) only, i.e. the step by O(dt^3)).

  Leading terms (derived in the chapter): q: O(dt^3) in both conventions; q-dot:
  (dt^2/4) (df/dq-dot) f ("fresh") and (dt^2/2) (df/dq-dot) f ("scheme", the Eq. 2.38 term), so
  O(dt^2) with velocity-dependent forces and O(dt^3) without.
* **global error**: the scheme run from the exact state at t = 0 to a fixed final time
  T = nsteps dt (kernel's own start, i.e. the "fresh" force at the first step), compared with
  the exact state at T.

:func:`fit_order` fits log(err) = p log(dt) + c by least squares and returns p with its standard
error.  :func:`derived_orders` states the orders derived in the chapter.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .integrate import evaluate_forces, velocity_verlet
from .model import ContactModel
from .neighbors import Contacts
from .packing import Packing

# reference tolerances of solve_ivp (DOP853); rtol must stay above 100 eps (scipy's limit)
REF_RTOL = 1e-13
REF_ATOL = 1e-13

CONVENTIONS = ("fresh", "scheme")


# --------------------------------------------------------------------------------------------
# small containers
# --------------------------------------------------------------------------------------------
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
        return State(self.q.copy(), self.qdot.copy(), self.xi.copy())


def state_errors(a: State, b: State) -> tuple[float, float, float]:
    """Max-norm differences (q [d], q-dot [d/t0], xi_T [d]; NaN when there is no history)."""
    eq = float(np.max(np.abs(a.q - b.q)))
    ev = float(np.max(np.abs(a.qdot - b.qdot)))
    ex = float(np.max(np.abs(a.xi - b.xi))) if a.xi.size else math.nan
    return eq, ev, ex


@dataclass
class ErrorCurve:
    """Errors of q, q-dot and xi_T versus dt.

    Attributes
    ----------
    kind : str
        ``"local"`` or ``"global"``.
    dt : ndarray
        Time steps [t0].
    q, qdot, xi : ndarray
        Max-norm errors [d], [d/t0], [d] (xi all NaN without history).
    convention : str
        Force used at the first step (``"fresh"`` or ``"scheme"``, see module docstring).
    t_final : float
        Final time T [t0] for global errors (NaN for local).
    """

    kind: str
    dt: np.ndarray
    q: np.ndarray
    qdot: np.ndarray
    xi: np.ndarray
    convention: str = "fresh"
    t_final: float = math.nan

    def fit(self, variable: str, **kw) -> "OrderFit":
        """:func:`fit_order` of ``variable`` in {"q", "qdot", "xi"} (keywords passed on)."""
        if variable not in ("q", "qdot", "xi"):
            raise ValueError(f"variable must be 'q', 'qdot' or 'xi', got {variable!r}")
        return fit_order(self.dt, getattr(self, variable), **kw)


@dataclass(frozen=True)
class OrderFit:
    """Least-squares fit log(err) = slope log(dt) + intercept.

    Attributes
    ----------
    slope : float
        Fitted order p (err ~ C dt^p).
    stderr : float
        Standard error of the slope (from the residual variance, n - 2 degrees of freedom);
        NaN when only two points were used.
    intercept : float
        log(C).
    n : int
        Number of points used.
    dt_min, dt_max : float
        Range of dt used [t0].
    half_slopes : tuple of float
        Slopes fitted separately on the larger-dt and smaller-dt halves of the points used
        (their difference measures the pre-asymptotic curvature).
    """

    slope: float
    stderr: float
    intercept: float
    n: int
    dt_min: float
    dt_max: float
    half_slopes: tuple = (math.nan, math.nan)

    @property
    def prefactor(self) -> float:
        """C of err ~ C dt^slope."""
        return math.exp(self.intercept)

    @property
    def curvature(self) -> float:
        """|slope(large-dt half) - slope(small-dt half)| (NaN with fewer than 6 points)."""
        return abs(self.half_slopes[0] - self.half_slopes[1])


def _lsq(x, y):
    n = x.size
    xm, ym = x.mean(), y.mean()
    sxx = np.sum((x - xm) ** 2)
    slope = float(np.sum((x - xm) * (y - ym)) / sxx)
    icpt = float(ym - slope * xm)
    if n > 2:
        res = y - (icpt + slope * x)
        se = float(math.sqrt(np.sum(res ** 2) / (n - 2) / sxx))
    else:
        se = math.nan
    return slope, se, icpt


def fit_order(dt, err, *, floor: float = 1e-13, dt_max: float = math.inf) -> OrderFit:
    """Order p of err ~ C dt^p by least squares on log-log.

    Parameters
    ----------
    dt, err : array_like
        Time steps [t0] (> 0) and errors (same length).
    floor : float
        Points with err < floor are excluded (round-off / reference-accuracy regime).
    dt_max : float
        Points with dt > dt_max are excluded (pre-asymptotic regime).

    Returns
    -------
    OrderFit

    Raises
    ------
    ValueError
        If the arrays differ in length, dt is not positive, or fewer than 3 points remain.
    """
    dt = np.asarray(dt, dtype=float)
    err = np.asarray(err, dtype=float)
    if dt.shape != err.shape or dt.ndim != 1:
        raise ValueError(f"dt and err must be 1-D of equal length, got {dt.shape} and {err.shape}")
    if not np.all(np.isfinite(dt)) or np.any(dt <= 0):
        raise ValueError("dt must be finite and > 0")
    if not (floor >= 0):
        raise ValueError(f"floor must be >= 0, got {floor}")
    m = np.isfinite(err) & (err > floor) & (dt <= dt_max)
    if m.sum() < 3:
        raise ValueError(f"need at least 3 points with err > floor = {floor:g} and dt <= "
                         f"{dt_max:g}, got {int(m.sum())}")
    x = np.log(dt[m])
    y = np.log(err[m])
    o = np.argsort(x)
    x, y = x[o], y[o]
    slope, se, icpt = _lsq(x, y)
    half = (math.nan, math.nan)
    if x.size >= 6:
        h = x.size // 2
        half = (_lsq(x[-h:], y[-h:])[0], _lsq(x[:h], y[:h])[0])   # (large dt, small dt)
    return OrderFit(slope, se, icpt, int(x.size), float(np.exp(x[0])), float(np.exp(x[-1])),
                    half)


def _check_dts(dts, name="dts"):
    dts = np.atleast_1d(np.asarray(dts, dtype=float))
    if dts.ndim != 1 or dts.size == 0 or not np.all(np.isfinite(dts)) or np.any(dts <= 0):
        raise ValueError(f"{name} must be a non-empty 1-D array of finite values > 0")
    return dts


def _check_convention(convention):
    if convention not in CONVENTIONS:
        raise ValueError(f"convention must be one of {CONVENTIONS}, got {convention!r}")
    return convention


# --------------------------------------------------------------------------------------------
# one degree of freedom
# --------------------------------------------------------------------------------------------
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
        return self.gamma > 0

    def acceleration(self, state: State, v=None) -> np.ndarray:
        """f(x, v) = -omega^2 x - gamma v [d/t0^2] (v defaults to the state's velocity)."""
        v = state.qdot if v is None else v
        return -self.omega ** 2 * state.q - self.gamma * v

    def reference(self, t: float) -> State:
        """Exact state at time t (any sign) [t0]."""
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
        return State(np.array([self.x0]), np.array([self.v0]))

    def fastest_rate(self) -> float:
        """Largest |eigenvalue| of the linear flow, = omega when underdamped [1/t0]."""
        return float(np.abs(np.linalg.eigvals(
            np.array([[0.0, 1.0], [-self.omega ** 2, -self.gamma]]))).max())

    def integrate(self, state: State, dt: float, nsteps: int, acc0=None) -> State:
        """:func:`verlet_1dof` from ``state``."""
        return verlet_1dof(self, state, dt, nsteps, acc0=acc0)


def verlet_1dof(osc: Oscillator, state: State, dt: float, nsteps: int, *, acc0=None) -> State:
    """Velocity Verlet of Eqs. (2.42)–(2.44) for an :class:`Oscillator`.

    Parameters
    ----------
    state : State
        Start (not modified).
    dt : float
        Time step [t0], > 0.
    nsteps : int
        Number of steps, >= 0.
    acc0 : ndarray, optional
        Acceleration used at the first step, f(q(t), Q(t - dt)) of Eq. (2.33); default the
        fresh f(q(t), q-dot(t)).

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


# --------------------------------------------------------------------------------------------
# two disks through the package's kernel
# --------------------------------------------------------------------------------------------
def default_two_disk_state(overlap: float = 0.04, angle: float = math.pi / 6) -> tuple:
    """Oblique impact with spin used by the chapter (large disk d = 1 and small d = 1/1.4).

    Centers at -/+ r n/2 with n = (cos angle, sin angle) and r = (d_0 + d_1)/2 - overlap;
    velocities (x, y, l-dot) = (-0.15, 0.25, 0.2) and (0.2, -0.1, -0.3) [d/t0] (approaching
    along n, fast tangential sliding so that n rotates, spins); xi_T = 0.01 u, u = (n_y, -n_x).

    Returns
    -------
    diam (2,), q0 (2, 3), v0 (2, 3), xi0 (2,)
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
        return self.model.velocity_dependent

    def initial(self) -> State:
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

        d xi_T / dt = v_T - (xi_T . dn/dt) n with projection, v_T without (module docstring).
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
        """A 2-grain :class:`Packing` holding state ``s`` (history written into its contacts)."""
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
        """Kernel's generalized acceleration F~/M at (q, xi_T) of ``s`` with velocity ``v``."""
        p = self.packing(s)
        F, _ = evaluate_forces(p, self.model, update=False, v=s.qdot if v is None else v)
        return F / self.gmass

    def integrate(self, s: State, dt: float, nsteps: int, acc0=None) -> State:
        """Advance ``s`` (not modified) by the kernel.

        ``acc0 is None``: :func:`velocity_verlet` (its first force is f(q, q-dot)).
        Otherwise one step of Eqs. (2.42)–(2.44) with the first-step acceleration ``acc0``,
        assembled from :func:`evaluate_forces` exactly as the kernel's loop does.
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
    acc0 : ndarray (N, 3)
        f~(q(t), Q(t - dt)) [d/t0^2] (Eq. 2.33).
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


# --------------------------------------------------------------------------------------------
# measurements
# --------------------------------------------------------------------------------------------
def first_step_acceleration(system, dt: float, convention: str):
    """Acceleration used by the first step from the exact state at t = 0.

    ``"fresh"``: None (the integrator evaluates f(q(0), q-dot(0)) itself).
    ``"scheme"``: f(q(0), Q(-dt)), Q(-dt) = q-dot(-dt) + dt f(q(-dt), q-dot(-dt)) / 2 with the
    exact state at -dt (Eqs. 2.33–2.35, recursion truncated after one level).
    """
    _check_convention(convention)
    if convention == "fresh":
        return None
    sm = system.reference(-dt)
    Qm = sm.qdot + 0.5 * dt * system.acceleration(sm)
    return system.acceleration(system.initial(), v=Qm)


def local_errors(system, dts, *, convention: str = "fresh") -> ErrorCurve:
    """One-step errors of q, q-dot, xi_T from the exact state at t = 0 (module docstring).

    Parameters
    ----------
    system : Oscillator or TwoDiskContact
    dts : array_like
        Time steps [t0], > 0.
    convention : {"fresh", "scheme"}
        Force used at the step's start.

    Returns
    -------
    ErrorCurve (kind "local").
    """
    dts = _check_dts(dts)
    _check_convention(convention)
    s0 = system.initial()
    out = np.empty((dts.size, 3))
    for k, dt in enumerate(dts):
        acc0 = first_step_acceleration(system, dt, convention)
        num = system.integrate(s0, dt, 1, acc0=acc0)
        out[k] = state_errors(num, system.reference(dt))
    return ErrorCurve("local", dts, out[:, 0], out[:, 1], out[:, 2], convention)


def step_counts(t_final: float, dt_max: float = 0.1, dt_min: float = 3e-4, n: int = 11):
    """Integer step counts giving about ``n`` log-spaced dt = t_final / nsteps in [dt_min, dt_max]."""
    if not (t_final > 0 and 0 < dt_min < dt_max):
        raise ValueError("need t_final > 0 and 0 < dt_min < dt_max")
    counts = np.unique(np.round(np.geomspace(t_final / dt_max, t_final / dt_min, n)).astype(int))
    return counts[counts >= 1]


def global_errors(system, t_final: float = 1.0, nsteps=None) -> ErrorCurve:
    """Errors at the fixed final time T = nsteps dt, from the exact state at t = 0.

    Parameters
    ----------
    system : Oscillator or TwoDiskContact
    t_final : float
        T [t0], > 0.
    nsteps : array_like of int, optional
        Step counts (default :func:`step_counts` of T: dt from 0.1 to 3e-4).

    Returns
    -------
    ErrorCurve (kind "global", convention "fresh": the integrator's own start).
    """
    if not (math.isfinite(t_final) and t_final > 0):
        raise ValueError(f"t_final must be finite and > 0, got {t_final}")
    counts = step_counts(t_final) if nsteps is None else np.asarray(nsteps, dtype=int)
    if counts.ndim != 1 or counts.size == 0 or np.any(counts < 1):
        raise ValueError("nsteps must be a non-empty 1-D array of integers >= 1")
    ref = system.reference(t_final)
    s0 = system.initial()
    dts = t_final / counts
    out = np.empty((counts.size, 3))
    for k, (n, dt) in enumerate(zip(counts, dts)):
        out[k] = state_errors(system.integrate(s0, dt, int(n)), ref)
    return ErrorCurve("global", dts, out[:, 0], out[:, 1], out[:, 2], "fresh", float(t_final))


def derived_orders(velocity_dependent: bool, history: bool = False,
                   rotating_normal: bool = True) -> dict:
    """Orders p of err ~ dt^p derived in Chapter 2 for Eqs. (2.42)–(2.44).

    Parameters
    ----------
    velocity_dependent : bool
        Forces depend on q-dot (dashpots, drag).
    history : bool
        A tangential history xi_T is integrated (frictional contact).
    rotating_normal : bool
        The contact normal rotates (oblique motion), so the history increment dt Q projected
        with the new-position normal n(t + dt) misses the midpoint rule by O(dt^2).

    Returns
    -------
    dict with keys ``local_q``, ``local_qdot``, ``local_xi``, ``global_q``, ``global_qdot``,
    ``global_xi`` (NaN where not applicable).

    Notes
    -----
    Local: q is O(dt^3) always; q-dot is O(dt^2) with velocity-dependent forces (the force at
    t + dt uses Q(t) = q-dot(t + dt) - dt f / 2 + O(dt^2)) and O(dt^3) otherwise (trapezoidal
    rule).  xi_T: the increment dt Q projected on the tangent of n(t + dt) differs from the
    exact integral of v_T by O(dt^2) when n rotates (and the projection shortens a rotated xi_T
    by |xi_T| (1 - cos d theta) = O(dt^2)), so O(dt^2) locally.
    Global: a systematic local error O(dt^{k+1}) in any state component gives O(dt^k)
    globally (N = T/dt steps, errors propagated by a bounded flow), so 2 for a conservative
    force of q alone, 1 as soon as the forces depend on the velocity or on a history whose
    local error is O(dt^2).
    """
    nan = math.nan
    xi_local = (2.0 if rotating_normal else 3.0) if history else nan
    first = velocity_dependent or (history and rotating_normal)
    g = 1.0 if first else 2.0
    return {"local_q": 3.0, "local_qdot": 2.0 if velocity_dependent else 3.0,
            "local_xi": xi_local, "global_q": g, "global_qdot": g,
            "global_xi": g if history else nan}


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


def expected_orders(system) -> dict:
    """:func:`derived_orders` for a system of :func:`standard_systems`."""
    return derived_orders(system.velocity_dependent, system.has_history,
                          rotating_normal=isinstance(system, TwoDiskContact))


# --------------------------------------------------------------------------------------------
# one call per system: curves, fits, derived orders
# --------------------------------------------------------------------------------------------
LOCAL_FLOOR = 1e-13
"""Local errors below this are not fitted: ~1000 eps |q| with |q| <~ 0.5 d, where round-off of
the step and the reference's accuracy (DOP853 at rtol = atol = 1e-13 over one step) take over."""
GLOBAL_FLOOR = 1e-11
"""Global errors below this are not fitted: the reference over T = 1 is accurate to ~1e-12."""
ASYMPTOTIC = 0.1
"""Fits use dt <= ASYMPTOTIC / rate, rate = :meth:`fastest_rate` of the system (dt rate <= 0.1)."""


@dataclass
class Measurement:
    """Local and global errors of one system with fitted and derived orders.

    Attributes
    ----------
    name : str
    rate : float
        Fastest rate of the linearised flow [1/t0]; fits use dt <= ``dt_fit_max``.
    dt_fit_max : float
        ASYMPTOTIC / rate [t0].
    local : dict of str -> ErrorCurve
        One curve per first-step convention ("fresh", "scheme").
    glob : ErrorCurve
        Errors at t_final.
    fits : dict
        ``fits[(kind, variable, convention)] -> OrderFit`` with kind in {"local", "global"}
        (global curves have convention "fresh"); absent where not applicable.
    expected : dict
        :func:`derived_orders`.
    qdot_ratio : float
        local q-dot error "scheme" / "fresh" at the smallest dt above the floor; the derivation
        predicts 2 for velocity-dependent forces (leading terms (dt^2/2) f df/dqdot versus
        (dt^2/4) f df/dqdot) and 1 otherwise (the conventions coincide).
    velocity_dependent, has_history : bool
    """

    name: str
    rate: float
    dt_fit_max: float
    local: dict
    glob: ErrorCurve
    fits: dict
    expected: dict
    qdot_ratio: float
    velocity_dependent: bool
    has_history: bool

    def order(self, kind: str, variable: str, convention: str = "fresh") -> OrderFit:
        """The fit of ``variable`` for ``kind`` ("local"/"global") and ``convention``."""
        key = (kind, variable, "fresh" if kind == "global" else convention)
        if key not in self.fits:
            raise KeyError(f"no fit for {key} in {self.name}")
        return self.fits[key]

    def rows(self):
        """Table rows (system, kind, convention, variable, slope, stderr, n, dt range, derived)."""
        out = []
        for (kind, var, conv), f in self.fits.items():
            out.append({"system": self.name, "kind": kind, "convention": conv, "variable": var,
                        "order": f.slope, "stderr": f.stderr, "curvature": f.curvature,
                        "points": f.n, "dt_min": f.dt_min, "dt_max": f.dt_max,
                        "derived": self.expected[f"{kind}_{var}"]})
        return out


def measure(system, *, local_dts=None, t_final: float = 1.0, nsteps=None,
            conventions=CONVENTIONS) -> Measurement:
    """Local errors (both conventions), global errors at ``t_final``, and their fitted orders.

    Parameters
    ----------
    system : Oscillator or TwoDiskContact
    local_dts : array_like, optional
        Steps for the local errors [t0] (default 16 log-spaced from 0.1 to 1e-5).
    t_final : float
        T for the global errors [t0].
    nsteps : array_like of int, optional
        Step counts for the global errors (default dt = T/nsteps from 0.1 to 1e-4, 10 points).
    conventions : sequence of str
        First-step conventions for the local errors.

    Returns
    -------
    Measurement
        Fits use dt <= ASYMPTOTIC / rate and errors above LOCAL_FLOOR / GLOBAL_FLOOR.
    """
    local_dts = np.geomspace(0.1, 1e-5, 16) if local_dts is None else _check_dts(local_dts)
    if nsteps is None:
        nsteps = step_counts(t_final, 0.1, 1e-4, 10)
    rate = system.fastest_rate()
    dtm = ASYMPTOTIC / rate
    local = {c: local_errors(system, local_dts, convention=c) for c in conventions}
    glob = global_errors(system, t_final, nsteps)
    variables = ("q", "qdot", "xi") if system.has_history else ("q", "qdot")
    fits = {}
    for c, curve in local.items():
        for v in variables:
            fits[("local", v, c)] = curve.fit(v, floor=LOCAL_FLOOR, dt_max=dtm)
    for v in variables:
        fits[("global", v, "fresh")] = glob.fit(v, floor=GLOBAL_FLOOR, dt_max=dtm)
    ratio = math.nan
    if "fresh" in local and "scheme" in local:
        f, s = local["fresh"], local["scheme"]
        ok = np.flatnonzero((f.qdot > LOCAL_FLOOR) & (s.qdot > LOCAL_FLOOR))
        if ok.size:
            k = ok[np.argmin(f.dt[ok])]
            ratio = float(s.qdot[k] / f.qdot[k])
    return Measurement(getattr(system, "name", type(system).__name__), rate, dtm, local, glob,
                       fits, expected_orders(system), ratio, bool(system.velocity_dependent),
                       bool(system.has_history))


def predicted_qdot_coefficient(system, convention: str = "fresh", h: float = 1e-6) -> float:
    """Leading coefficient C of the local q-dot error |e| ~ C dt^2 predicted by the derivation.

    e = -(c dt^2) (d f~/d q-dot) f~ + O(dt^3) at the start state, with c = 1/4 for the "fresh"
    first-step force and c = 1/2 for the scheme's own force (the Eq. 2.38 term), f~ the
    generalized acceleration.  The directional derivative is taken by central differences of the
    system's acceleration (the force kernel for :class:`TwoDiskContact`) with step ``h`` [t0].

    Returns
    -------
    float
        max-norm of c (d f~/d q-dot) f~ [d / t0^3]; 0 for velocity-independent forces.
    """
    _check_convention(convention)
    c = 0.25 if convention == "fresh" else 0.5
    s = system.initial()
    a = system.acceleration(s)
    jp = system.acceleration(s, v=s.qdot + h * a)
    jm = system.acceleration(s, v=s.qdot - h * a)
    return float(np.max(np.abs(c * (jp - jm) / (2 * h))))


def measured_qdot_coefficient(curve: ErrorCurve, floor: float = LOCAL_FLOOR) -> float:
    """err_qdot / dt^2 at the smallest dt of a local curve whose error exceeds ``floor``."""
    ok = np.flatnonzero(curve.qdot > floor)
    if ok.size == 0:
        raise ValueError("no local q-dot error above the floor")
    k = ok[np.argmin(curve.dt[ok])]
    return float(curve.qdot[k] / curve.dt[k] ** 2)


ORDER_ALLOWANCE = 0.05
"""Allowance added to a fitted order's tolerance for the next term of the error expansion that
the least-squares slope cannot resolve inside the window (dt rate <= 0.1 bends a log-log slope
by <~ 0.05 when the next coefficient is of the order of the leading one)."""


def order_tolerance(fit: OrderFit) -> float:
    """Tolerance on |fitted - derived order|: 3 stderr + pre-asymptotic curvature + allowance.

    The curvature (difference of the slopes of the two halves of the window, measured) is
    replaced by 0.2 when fewer than 6 points were fitted.
    """
    curv = fit.curvature if math.isfinite(fit.curvature) else 0.2
    se = fit.stderr if math.isfinite(fit.stderr) else 0.2
    return 3.0 * se + curv + ORDER_ALLOWANCE


def scale_grids(scale: str) -> dict:
    """dt grids of Chapter 2 per scale ('quick': 16 local / 10 global points, no variants;
    'paper': 31 / 19 points and the variant systems)."""
    if scale not in ("quick", "paper"):
        raise ValueError(f"scale must be 'quick' or 'paper', got {scale!r}")
    if scale == "quick":
        return {"local_dts": np.geomspace(0.1, 1e-5, 16),
                "nsteps": step_counts(1.0, 0.1, 1e-4, 10), "t_final": 1.0, "variants": False}
    return {"local_dts": np.geomspace(0.1, 1e-5, 31),
            "nsteps": step_counts(1.0, 0.1, 1e-4, 19), "t_final": 1.0, "variants": True}


def run_chapter2(scale: str = "quick") -> dict:
    """:func:`measure` for every system of :func:`standard_systems` on the grids of the scale.

    Returns
    -------
    dict name -> Measurement
    """
    g = scale_grids(scale)
    systems = standard_systems(include_variants=g["variants"])
    return {name: measure(s, local_dts=g["local_dts"], t_final=g["t_final"], nsteps=g["nsteps"])
            for name, s in systems.items()}


def central_impact_system(model: ContactModel, name: str = "central_impact") -> TwoDiskContact:
    """Control for the history update: central approach with spins, so dn/dt = 0 at t = 0.

    Same disks, overlap and xi_T(0) as :func:`default_two_disk_state` with n = (1, 0) and
    velocities (x, y, l-dot) = (-0.1, 0, 0.2), (0.1, 0, 0.3) [d/t0]: the tangential relative
    velocity comes from the spins only and the normal starts without rotating, so the
    O(dt^2) term of the local xi_T error (proportional to dn/dt) vanishes at t = 0 and the
    derivation predicts a local xi_T error O(dt^3).
    """
    diam, q0, _, xi0 = default_two_disk_state(angle=0.0)
    v0 = np.array([[-0.1, 0.0, 0.2], [0.1, 0.0, 0.3]])
    return TwoDiskContact(model, q0, v0, xi0, diam, name=name)
