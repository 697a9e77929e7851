"""Contact geometry of a packing: the one pass over the touching pairs that every matrix uses.

:func:`contact_geometry` evaluates, for the pairs of the stored pair list that touch, the
separation r_ij = r_i - r_j (the force kernel's Lees–Edwards image and arithmetic,
:func:`thesis_repro.kernel.geometry.lees_edwards_separation`), the normal and tangent, the overlap, the
stored tangential history, and the contact forces and stiffnesses of a contact law.  The Jacobian
(Eq. 3.20), the Hessian (Eq. 4.20), the effective Hessian (App. E), the affine force derivative,
the stress gradients (Eqs. 3.16, 4.15), the printed App. B elements and Err (Eq. F.1) are all
built from it (:mod:`thesis_repro.analysis.matrices`, :mod:`thesis_repro.analysis.printed`).

Guard for vanishing overlap: the history term c_h e0 = k_T e0 / (2 xi_N^{1/2}) of the
Hertz-scaled tangential spring is the true derivative of the kernel's force and diverges as
xi_N -> 0 at fixed xi_T.  Overlaps are resolved only to the round-off of r_ij, so xi_N is clipped
from below at ``xn_floor`` (default ``XN_FLOOR_ULPS * eps * max(L, 1)``, 64 ulp of the largest
coordinate) in that factor only; contacts with xi_N <= 0 are not contacts, exactly as in the
kernel.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from thesis_repro.kernel.geometry import lees_edwards_separation
from thesis_repro.kernel.guards import check_no_coincident, check_packing
from thesis_repro.kernel.model import ContactModel

#: multiple of eps * max(L, 1) below which xi_N is not resolved (guard of the xi_N^{-1/2} terms)
XN_FLOOR_ULPS = 64.0

__all__ = ["ContactGeometry", "contact_geometry", "default_xn_floor", "XN_FLOOR_ULPS",
           "active_dofs", "contact_keys", "err_f1"]


@dataclass
class ContactGeometry:
    """Geometry and forces of the touching pairs, with the force kernel's arithmetic.

    P below is the number of touching pairs.

    Attributes
    ----------
    i, j : (P,) int64
        Pair indices, i < j; the force f acts on i, -f on j.
    rx, ry, r : (P,)
        Minimum-image separation r_i - r_j and its length [d].
    n, u : (P, 2)
        Normal n = r / r and tangent u = (n^y, -n^x).
    xn : (P,)
        Overlap xi_N = (d_i + d_j)/2 - r > 0 [d].
    k : (P,)
        Lees–Edwards image index in y (image of j at r_j + k (offset, L) + m (L, 0)).
    xi : (P, 2)
        Stored history xi_T (zero where ``touch == 0``, as the kernel reads it) [d].
    e0 : (P, 2)
        Tangential spring vector the kernel uses at dq = 0 (P xi with the projection of
        Eq. 3.9 / 4.10, xi without; zero for a frictionless law) [d].
    fn, dfn : (P,)
        f_N(xi_N) [force] and df_N/dxi_N [force/d] (Eqs. 3.3, 4.8).
    ke, ch : (P,)
        Tangential stiffness k_e (k_T xi_N^{1/2} Hertz-scaled, k_T linear) [force/d] and
        c_h = dk_e/dxi_N (guarded, module doc) [force/d^2].
    f, ft : (P, 2)
        Total elastic force on i from j and its tangential part [force].
    """

    i: np.ndarray
    j: np.ndarray
    rx: np.ndarray
    ry: np.ndarray
    r: np.ndarray
    n: np.ndarray
    u: np.ndarray
    xn: np.ndarray
    k: np.ndarray
    xi: np.ndarray
    e0: np.ndarray
    fn: np.ndarray
    dfn: np.ndarray
    ke: np.ndarray
    ch: np.ndarray
    f: np.ndarray
    ft: np.ndarray

    def subset(self, mask) -> "ContactGeometry":
        """The pairs selected by ``mask`` (every per-pair array cut the same way).

        Parameters
        ----------
        mask : (P,) bool ndarray
            Pairs to keep.

        Returns
        -------
        ContactGeometry
        """
        mask = np.asarray(mask, bool)
        if mask.shape != self.r.shape:
            raise ValueError(f"mask must have shape {self.r.shape} (one entry per pair), "
                             f"got {mask.shape}")
        return ContactGeometry(**{f.name: getattr(self, f.name)[mask] for f in fields(self)})


def _check_model(model):
    if not isinstance(model, ContactModel):
        raise ValueError(f"model must be a ContactModel, got {type(model).__name__}")


def default_xn_floor(packing) -> float:
    """Resolution of xi_N: ``XN_FLOOR_ULPS * eps * max(L, 1)`` [d] (guard of xi_N^{-1/2}).

    Parameters
    ----------
    packing : Packing
        The state; only its box side L [d] is read.

    Returns
    -------
    float
        The floor of xi_N [d].
    """
    return XN_FLOOR_ULPS * np.finfo(float).eps * max(float(packing.L), 1.0)


def contact_geometry(packing, model: ContactModel | None = None, *,
                     xn_floor: float | None = None) -> ContactGeometry:
    """Touching pairs of ``packing`` with geometry, forces and stiffnesses (vectorised numpy).

    The minimum image and its arithmetic, the contact test ``r^2 < ((d_i + d_j)/2)^2`` and the
    use of the stored history only where ``touch == 1`` are the force kernel's
    (``forces.pair_kernel``); Eqs. (3.3)-(3.9) for Hertz, (4.8)-(4.10) for Hooke.

    Parameters
    ----------
    packing : Packing
    model : ContactModel, optional
        Contact law of the forces and stiffnesses (default: frictionless Hertz with k_N = 1,
        for the geometry alone).  Coulomb slip (finite ``mu``) is accepted only while no
        contact slides.
    xn_floor : float, optional
        Lower clip of xi_N in the xi_N^{-1/2} factor [d]; default :func:`default_xn_floor`.

    Returns
    -------
    ContactGeometry
    """
    if model is None:
        model = ContactModel(normal="hertz")
    _check_model(model)
    check_packing(packing)
    packing.ensure_contacts()
    c = packing.contacts
    if xn_floor is None:
        xn_floor = default_xn_floor(packing)
    else:
        xn_floor = float(xn_floor)
        if not (math.isfinite(xn_floor) and xn_floor > 0):
            raise ValueError(f"xn_floor must be finite and > 0, got {xn_floor}")
    pi, pj = c.pi, c.pj
    rx, ry, k, _ = lees_edwards_separation(packing.q, pi, pj, packing.L, packing.offset)
    r2 = rx * rx + ry * ry
    dsum = 0.5 * (packing.diam[pi] + packing.diam[pj])
    m = r2 < dsum * dsum
    i, j = pi[m], pj[m]
    rx, ry, k, dsum = rx[m], ry[m], k[m], dsum[m]
    r = np.sqrt(r2[m])
    check_no_coincident(r, i, j, packing, dsum)
    n = np.stack([rx / r, ry / r], axis=1)
    u = np.stack([n[:, 1], -n[:, 0]], axis=1)
    xn = dsum - r
    sq = np.sqrt(np.maximum(xn, 0.0))
    kn, kt = model.kn, model.kt
    hertz, fric, tang_hertz, proj, slip = model.static_key[:5]
    if hertz:
        fn = kn * xn * sq
        dfn = 1.5 * kn * sq
    else:
        fn = kn * xn
        dfn = np.full_like(xn, kn)
    P = len(i)
    xi = c.xi[m] * c.touch[m].astype(bool)[:, None]
    if fric:
        if proj:
            e0 = xi - np.sum(xi * n, axis=1)[:, None] * n
        else:
            e0 = xi.copy()
        if tang_hertz:
            ke = kt * sq
            ch = 0.5 * kt / np.sqrt(np.maximum(xn, xn_floor))
        else:
            ke = np.full(P, kt)
            ch = np.zeros(P)
        ft = -ke[:, None] * e0
        if slip:
            ftm = np.hypot(ft[:, 0], ft[:, 1])
            if np.any(ftm >= model.mu * fn):
                raise ValueError("the Jacobian of sliding contacts (|f_T| >= mu f_N) is not "
                                 "implemented; use mu = inf (the thesis's model) or a state "
                                 "without sliding contacts")
    else:
        e0 = np.zeros((P, 2))
        ke = np.zeros(P)
        ch = np.zeros(P)
        ft = np.zeros((P, 2))
    f = fn[:, None] * n + ft
    return ContactGeometry(i, j, rx, ry, r, n, u, xn, k, xi, e0, fn, dfn, ke, ch, f, ft)


def active_dofs(packing, model: ContactModel, geometry: ContactGeometry | None = None
                ) -> np.ndarray:
    """Flat indices 3 i + alpha of the generalized coordinates that carry stiffness.

    Grains without any contact (rattlers of zero coordination) are dropped with all their
    coordinates; for a frictionless model (k_T = 0) every l-coordinate is dropped.

    Parameters
    ----------
    packing : Packing
    model : ContactModel
    geometry : ContactGeometry, optional
        :func:`contact_geometry` of this state (computed if omitted).

    Returns
    -------
    ndarray of int, sorted
    """
    g = contact_geometry(packing, model) if geometry is None else geometry
    z = np.bincount(np.concatenate([g.i, g.j]), minlength=packing.n)
    grains = np.flatnonzero(z > 0)
    comps = (0, 1, 2) if model.frictional else (0, 1)
    return np.sort((3 * grains[:, None] + np.array(comps)[None, :]).ravel())


def contact_keys(packing, geometry: ContactGeometry | None = None) -> np.ndarray:
    """Sorted keys i N + j of the touching pairs (to count contacts created or broken).

    Parameters
    ----------
    packing : Packing
        The state (positions [d], diameters [d]).
    geometry : ContactGeometry, optional
        :func:`contact_geometry` of this state (computed if omitted).

    Returns
    -------
    ndarray of int, sorted
        One key i N + j per touching pair, i < j.
    """
    g = contact_geometry(packing) if geometry is None else geometry
    return np.sort(g.i * packing.n + g.j)


def err_f1(packing, model: ContactModel | None = None,
           geometry: ContactGeometry | None = None) -> float:
    """Err = max over touching contacts of |(xi_T . n) n| / |xi_T| (Eq. F.1), dimensionless.

    xi_T is the stored integrated tangential displacement; with ``projection=False`` it is the
    plain integral of Eq. (4.10)'s first term, with the projection it has already been
    projected at the last update (then Err measures round-off only).  The normal is the
    kernel's (r_ij rounded once, :func:`thesis_repro.kernel.geometry.lees_edwards_separation`), so the
    plain separation's ulp(L)/|r| error is not counted as Err.  Contacts with xi_T = 0 are
    skipped.

    Parameters
    ----------
    packing : Packing
        The state with its stored history xi_T [d].
    model : ContactModel, optional
        Contact law passed to :func:`contact_geometry` (default: its default).
    geometry : ContactGeometry, optional
        :func:`contact_geometry` of this state (computed if omitted).

    Returns
    -------
    float
        Err of Eq. (F.1) [dimensionless]; 0 when no contact carries xi_T.
    """
    g = contact_geometry(packing, model) if geometry is None else geometry
    xi = g.xi
    nrm = np.hypot(xi[:, 0], xi[:, 1])
    ok = nrm > 0
    if not ok.any():
        return 0.0
    rx, ry = g.rx[ok], g.ry[ok]
    r = np.hypot(rx, ry)
    xin = np.abs(xi[ok, 0] * rx / r + xi[ok, 1] * ry / r)
    return float(np.max(xin / nrm[ok]))
