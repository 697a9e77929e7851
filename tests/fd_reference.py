"""Finite-difference reference derivatives of the force kernel itself (tests only).

Independent of ``thesis_repro.analysis.matrices``: every derivative is a central difference of
``evaluate_forces`` with the kernel's own tangential increment rule (``dq`` = the displacement,
``update=False``), so the tests of modes/rigidity do not depend on the analytic Jacobian.
"""
from __future__ import annotations

import numpy as np

from thesis_repro.kernel.integrate import evaluate_forces


def _probe(p, model, dq=None, dgamma=0.0):
    q0 = p.q.copy()
    g0 = p.gamma
    n = p.n
    dq_full = np.zeros((n, 3)) if dq is None else dq
    p.q += dq_full
    if dgamma:
        p.q[:, 0] += dgamma * q0[:, 1]
        p.gamma = g0 + dgamma
    try:
        F, obs = evaluate_forces(p, model, v=np.zeros((n, 3)), dq=dq_full, update=False)
    finally:
        p.q[:] = q0
        p.gamma = g0
    return F.ravel(), obs["sigma_xy"]


def jacobian_fd(p, model, h=1e-7):
    """J = -dF~/dq (Eq. 3.20) by central differences, dense (3N, 3N)."""
    n = p.n
    J = np.zeros((3 * n, 3 * n))
    for c in range(3 * n):
        d = np.zeros((n, 3))
        d.flat[c] = h
        Fp, _ = _probe(p, model, d)
        Fm, _ = _probe(p, model, -d)
        J[:, c] = -(Fp - Fm) / (2 * h)
    return J


def affine_force_fd(p, model, h=1e-7):
    """b = dF~/dgamma of the affine step (x += dgamma y, offset += dgamma L, xi_T untouched)."""
    Fp, _ = _probe(p, model, dgamma=h)
    Fm, _ = _probe(p, model, dgamma=-h)
    return (Fp - Fm) / (2 * h)


def affine_stress_fd(p, model, h=1e-7):
    """G_A = d sigma_xy / d gamma of the affine step."""
    _, sp_ = _probe(p, model, dgamma=h)
    _, sm = _probe(p, model, dgamma=-h)
    return (sp_ - sm) / (2 * h)


def stress_gradient_fd(p, model, h=1e-7):
    """d sigma_xy / dq (3N,) with the history following the displacement."""
    n = p.n
    s = np.zeros(3 * n)
    for c in range(3 * n):
        d = np.zeros((n, 3))
        d.flat[c] = h
        _, a = _probe(p, model, d)
        _, b = _probe(p, model, -d)
        s[c] = (a - b) / (2 * h)
    return s
