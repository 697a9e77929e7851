"""Contact models: which physics a scene carries.

A :class:`ContactModel` holds two kinds of information:

* **static choices** (normal law, tangential spring on/off and its scaling, projection of the
  tangential history onto the tangent line, Coulomb slip on/off, dissipation kind).  Each
  combination selects a numba force kernel compiled for exactly that combination
  (:func:`thesis_repro.kernel.forces.force_kernel`), so a frictionless scene never pays for rotations and
  a slip-free scene never evaluates the Coulomb test;
* **numeric parameters** (k_N, k_T, mu, eta) passed to that kernel at run time.

Units: lengths in units of the large diameter d, masses in units of m (mass of a large grain),
stiffnesses in units of k_N.  With Hertzian contacts k_N has units force / length^{3/2}; with Hooke
contacts force / length.  ``eta`` is a contact dashpot coefficient (force / velocity) for
``damping="contact"`` and a rate (1 / time) for ``damping="drag"``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

NORMAL_LAWS = ("hertz", "hooke")
TANGENTIAL_LAWS = ("hertz", "linear")
DAMPING_KINDS = ("none", "contact", "drag")


def _check_finite_nonneg(name: str, value: float, *, allow_inf: bool = False) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number, got {value!r}") from None
    if math.isnan(value) or (math.isinf(value) and not allow_inf):
        raise ValueError(f"{name} must be finite, got {value}")
    if value < 0:
        raise ValueError(f"{name} must be >= 0, got {value}")
    return value


@dataclass(frozen=True)
class ContactModel:
    """Inter-grain force law, Eqs. (2.9)-(2.13), (3.7)-(3.9), (4.8)-(4.10).

    Parameters
    ----------
    normal : {"hertz", "hooke"}
        Normal elastic force k_N xi_N^{3/2} n (Eq. 3.7) or k_N xi_N n (Eq. 4.8).
    kt : float
        Tangential stiffness k_T >= 0 [same units as k_N].  ``kt == 0`` is the frictionless
        model: no tangential history and no torques are computed at all.
    kn : float
        Normal stiffness k_N > 0 [k_N] (default 1, the internal unit).
    tangential : {"hertz", "linear"} or None
        Scaling of the tangential spring: k_T xi_N^{1/2} xi_T (Eq. 3.8) or k_T xi_T (Eq. 4.9).
        Default: "hertz" for a Hertzian normal law, "linear" for Hooke.
    projection : bool
        Remove the component of the integrated tangential displacement along the current
        normal after each increment (second term of Eq. 3.9 / 4.10).  Default True.
    mu : float
        Coulomb friction coefficient of Eq. (2.13) [dimensionless]; ``math.inf`` (default) means
        no slip, as in both chapters of the thesis.
    damping : {"none", "contact", "drag"}
        Dissipation: none; contact dashpots -eta v_N, -eta v_T (Eqs. 3.7-3.8); drag
        -m_i eta v_i, -I_i eta omega_i (Eqs. 4.4-4.5).
    eta : float
        Damping coefficient: [force / velocity, i.e. (m k_N)^{1/2} d^{1/4} for Hertz] for
        ``damping="contact"``, [1/t0] for ``damping="drag"``; ignored when ``damping == "none"``.
    """

    normal: str = "hertz"
    kt: float = 0.0
    kn: float = 1.0
    tangential: str | None = None
    projection: bool = True
    mu: float = math.inf
    damping: str = "none"
    eta: float = 0.0
    _static: tuple = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        if self.normal not in NORMAL_LAWS:
            raise ValueError(f"normal must be one of {NORMAL_LAWS}, got {self.normal!r}")
        kn = _check_finite_nonneg("kn", self.kn)
        if kn <= 0:
            raise ValueError(f"kn must be > 0, got {kn}")
        kt = _check_finite_nonneg("kt (k_T, allowed range kt >= 0)", self.kt)
        tang = self.tangential
        if tang is None:
            tang = "hertz" if self.normal == "hertz" else "linear"
        if tang not in TANGENTIAL_LAWS:
            raise ValueError(f"tangential must be one of {TANGENTIAL_LAWS} or None, got {tang!r}")
        mu = _check_finite_nonneg("mu", self.mu, allow_inf=True)
        if self.damping not in DAMPING_KINDS:
            raise ValueError(f"damping must be one of {DAMPING_KINDS}, got {self.damping!r}")
        eta = _check_finite_nonneg("eta", self.eta)
        object.__setattr__(self, "kn", kn)
        object.__setattr__(self, "kt", kt)
        object.__setattr__(self, "tangential", tang)
        object.__setattr__(self, "mu", mu)
        object.__setattr__(self, "eta", eta)
        object.__setattr__(self, "projection", bool(self.projection))
        friction = kt > 0.0
        static = (
            self.normal == "hertz",
            friction,
            friction and tang == "hertz",
            friction and self.projection,
            friction and math.isfinite(mu),
            self.damping == "contact" and eta > 0,
            self.damping == "drag" and eta > 0,
        )
        object.__setattr__(self, "_static", static)

    # --- derived -----------------------------------------------------------------------
    @property
    def frictional(self) -> bool:
        """True when a tangential spring (and hence rotations) is carried."""
        return self._static[1]

    @property
    def static_key(self) -> tuple:
        """Tuple of booleans selecting the compiled kernel (see ``forces.force_kernel``)."""
        return self._static

    @property
    def velocity_dependent(self) -> bool:
        """True when forces depend on velocities (dashpots or drag)."""
        return self._static[5] or self._static[6]

    def params(self) -> np.ndarray:
        """Runtime numeric parameters ``[k_N, k_T, mu, eta]`` for the kernel.

        Returns
        -------
        (4,) float64 ndarray
            ``[kn, kt, mu, eta]`` in the units of the fields; an infinite ``mu`` (no slip) is passed
            as 0, which the slip-free kernels never read.
        """
        mu = self.mu if math.isfinite(self.mu) else 0.0
        return np.array([self.kn, self.kt, mu, self.eta], dtype=np.float64)

    def frictionless(self) -> "ContactModel":
        """Same normal law with k_T = 0 and no dissipation (the preparation potential, Eq. 2.16).

        Returns
        -------
        ContactModel
        """
        return ContactModel(normal=self.normal, kt=0.0, kn=self.kn)

    def with_(self, **changes) -> "ContactModel":
        """Copy with some fields changed (validated again).

        Parameters
        ----------
        **changes
            Field names of :class:`ContactModel` and their new values (units as in the class).

        Returns
        -------
        ContactModel
        """
        kw = dict(normal=self.normal, kt=self.kt, kn=self.kn, tangential=self.tangential,
                  projection=self.projection, mu=self.mu, damping=self.damping, eta=self.eta)
        kw.update(changes)
        return ContactModel(**kw)


def thesis_hertz(kt_over_kn: float, *, damping: str = "contact") -> ContactModel:
    """The Chapter 3 model: Hertz normal, Hertz-scaled tangential spring, contact dashpots
    with eta_D = (m k_N)^{1/2} d^{1/4} = 1 in internal units, no slip (Sec. 3.2).

    Parameters
    ----------
    kt_over_kn : float
        k_T / k_N [dimensionless] (Eq. 3.8), >= 0.
    damping : {"contact", "none", "drag"}
        Dissipation kind (see :class:`ContactModel`); Chapter 3 uses contact dashpots.

    Returns
    -------
    ContactModel
    """
    return ContactModel(normal="hertz", kt=kt_over_kn, damping=damping,
                        eta=1.0 if damping != "none" else 0.0)


def thesis_harmonic(kt_over_kn: float = 1.0, *, projection: bool = True,
                    damping: str = "drag") -> ContactModel:
    """The Chapter 4 model: Hooke normal and linear tangential spring, drag
    eta_D = (k_N/m)^{1/2} = 1 in internal units, no dashpots, no slip (Sec. 4.2).

    Parameters
    ----------
    kt_over_kn : float
        k_T / k_N [dimensionless] (Eq. 4.9), >= 0.
    projection : bool
        Project the tangential history onto the tangent line (second term of Eq. 4.10).
    damping : {"drag", "none", "contact"}
        Dissipation kind (see :class:`ContactModel`); Chapter 4 uses drag (Eqs. 4.4-4.5).

    Returns
    -------
    ContactModel
    """
    return ContactModel(normal="hooke", kt=kt_over_kn, projection=projection, damping=damping,
                        eta=1.0 if damping != "none" else 0.0)
