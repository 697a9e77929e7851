"""Small builders shared by the kernel unit tests (tests only, no physics of its own).

* :func:`make_packing` — a :class:`~thesis_repro.Packing` from explicit coordinates and diameters
  (m_i = d_i^2, I_i = m_i d_i^2 / 8 as in ``new_packing``).
* :func:`random_state` — a random overlapping packing with random velocities and random
  tangential histories on the touching pairs, so every branch of a kernel does work.
* :func:`pair_forces` — the force kernel run on ONE pair, so per-pair identities (Newton's third
  law, F~^l_i = F~^l_j) can be checked on the kernel's own output.
* :func:`all_models` — every static combination of :class:`~thesis_repro.ContactModel`.
"""
from __future__ import annotations

import itertools
import math

import numpy as np

from thesis_repro import ContactModel, Packing, new_packing
from thesis_repro.kernel.forces import force_kernel
from thesis_repro.kernel.geometry import pair_separation
from thesis_repro.kernel.neighbors import Contacts

EPS = np.finfo(float).eps


def make_packing(q, diam, L, gamma=0.0, v=None, skin=0.3) -> Packing:
    q = np.array(q, dtype=float)
    diam = np.array(diam, dtype=float)
    mass = diam**2
    v = np.zeros_like(q) if v is None else np.array(v, dtype=float)
    return Packing(q, v, diam, mass, mass * diam**2 / 8.0, float(L), float(gamma), Contacts(skin))


def touching_mask(p):
    """Boolean mask over ``p.contacts`` pairs that overlap now, and their minimum-image data."""
    c = p.contacts
    rx, ry, k = pair_separation(p.q, c.pi, c.pj, p.L, p.gamma)
    r = np.hypot(rx, ry)
    xn = 0.5 * (p.diam[c.pi] + p.diam[c.pj]) - r
    return xn > 0, rx, ry, k, xn


def random_state(n=24, phi=0.8, seed=0, gamma=0.0, xi_scale=0.05, v_scale=0.1):
    """Random overlapping packing with velocities and tangential history on touching pairs."""
    rng = np.random.default_rng(seed)
    p = new_packing(n, phi, rng=rng)
    p.q[:, 2] = rng.normal(0.0, 0.3, n)
    p.v[:] = rng.normal(0.0, v_scale, (n, 3))
    if gamma:
        p.gamma = gamma
    p.ensure_contacts()
    m, *_ = touching_mask(p)
    c = p.contacts
    c.xi[m] = rng.normal(0.0, xi_scale, (int(m.sum()), 2))
    c.touch[m] = 1
    return p


def pair_forces(p, model, i, j, xi=None, touch=1, v=None, dq=None, gamma_dot=0.0,
                doffset=0.0):
    """Generalized forces (N, 3) from the single pair (i, j) (i < j) through the compiled kernel,
    with all other pairs switched off; drag is not a pair force and is excluded by v = 0 only
    when the caller passes ``v`` so."""
    n = p.n
    pi = np.array([i], np.int64)
    pj = np.array([j], np.int64)
    xia = np.zeros((1, 2)) if xi is None else np.array(xi, float).reshape(1, 2).copy()
    ta = np.array([touch], np.uint8)
    v = p.v if v is None else v
    dq = np.zeros((n, 3)) if dq is None else dq
    F = np.empty((n, 3))
    obs = np.zeros(4)
    force_kernel(model.static_key)(p.q, v, dq, p.diam, p.gmass, p.L, p.offset,
                                   gamma_dot * p.L, doffset, pi, pj, xia, ta, model.params(),
                                   False, F, obs)
    return F, obs


def all_models(kt=0.7, mu=0.3, eta=0.8):
    """Every static combination of the contact model (default tangential law per normal law,
    plus the two cross combinations hertz-normal/linear-tangential and hooke/hertz)."""
    out = []
    for normal in ("hertz", "hooke"):
        for damping in ("none", "contact", "drag"):
            e = eta if damping != "none" else 0.0
            out.append(ContactModel(normal=normal, kt=0.0, damping=damping, eta=e))
            for proj, slip in itertools.product((True, False), (math.inf, mu)):
                out.append(ContactModel(normal=normal, kt=kt, projection=proj, mu=slip,
                                        damping=damping, eta=e))
    out.append(ContactModel(normal="hertz", kt=kt, tangential="linear"))
    out.append(ContactModel(normal="hooke", kt=kt, tangential="hertz", mu=mu, damping="contact",
                            eta=eta))
    return out


def model_id(m: ContactModel) -> str:
    if not m.frictional:
        return f"{m.normal}-kt0-{m.damping}"
    return (f"{m.normal}-{m.tangential}-{'proj' if m.projection else 'noproj'}-"
            f"{'mu' if math.isfinite(m.mu) else 'noslip'}-{m.damping}")
