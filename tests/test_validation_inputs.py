"""Bad inputs raise ValueError naming the argument (and its allowed range where there is one)."""
from __future__ import annotations

import math

import numpy as np
import pytest

import thesis_repro as tr
from thesis_repro import ContactModel
from thesis_repro.kernel.neighbors import Contacts
from thesis_repro.protocols.prepare import compress, relax, relax_damped, rescale_to, step_strain

HERTZ = ContactModel(normal="hertz", kt=0.0)


def _good(n=4):
    d = np.array([1.0, 1.0, 1 / 1.4, 1 / 1.4])[:n]
    q = np.array([[0.5, 0.5, 0], [2.0, 0.5, 0], [0.5, 2.0, 0], [2.0, 2.0, 0]])[:n]
    return dict(q=q, v=np.zeros((n, 3)), diam=d, mass=d**2, inertia=d**4 / 8, L=4.0)


def _packing(**changes):
    kw = _good()
    kw.update(changes)
    return tr.Packing(**kw)


def _nan_at(a):
    a = np.array(a, float)
    a.flat[1] = math.nan
    return a


CASES = {
    # N odd or < 2
    "N odd": (lambda: tr.new_packing(15, 0.8, seed=0), r"\bN\b.*even"),
    "N < 2": (lambda: tr.new_packing(0, 0.8, seed=0), r"\bN\b.*>= 2"),
    "N float": (lambda: tr.new_packing(16.0, 0.8, seed=0), r"\bN\b"),
    "random_start N odd": (lambda: tr.random_start(7, HERTZ, seed=0), r"\bN\b"),
    # phi outside (0, 1)
    "phi 0": (lambda: tr.new_packing(16, 0.0, seed=0), r"phi.*\(0, 1\)"),
    "phi 1": (lambda: tr.new_packing(16, 1.0, seed=0), r"phi.*\(0, 1\)"),
    "phi nan": (lambda: tr.new_packing(16, math.nan, seed=0), r"phi"),
    "phi_ini": (lambda: tr.random_start(16, HERTZ, seed=0, phi_ini=1.2), r"phi"),
    "compress phis": (lambda: compress(tr.new_packing(16, 0.5, seed=0), HERTZ, [1.5]), r"phis"),
    "compress below": (lambda: compress(tr.new_packing(16, 0.5, seed=0), HERTZ, [0.4]), r"phis"),
    "rescale": (lambda: rescale_to(tr.new_packing(16, 0.5, seed=0), -0.1), r"phi_new"),
    "increment": (lambda: compress(tr.new_packing(16, 0.5, seed=0), HERTZ, [0.6],
                                   increment=0.0), r"increment"),
    # stiffness
    "kn 0": (lambda: ContactModel(kn=0.0), r"\bkn\b.*> 0"),
    "kn < 0": (lambda: ContactModel(kn=-1.0), r"\bkn\b"),
    "kn inf": (lambda: ContactModel(kn=math.inf), r"\bkn\b"),
    "kt < 0": (lambda: ContactModel(kt=-1e-3), r"\bkt\b.*>= 0"),
    "kt nan": (lambda: ContactModel(kt=math.nan), r"\bkt\b"),
    "kT/kN < 0 hertz": (lambda: tr.thesis_hertz(-1e-4), r"\bkt\b"),
    "kT/kN < 0 harmonic": (lambda: tr.thesis_harmonic(-1.0), r"\bkt\b"),
    "mu < 0": (lambda: ContactModel(kt=1.0, mu=-0.1), r"\bmu\b"),
    "eta < 0": (lambda: ContactModel(damping="drag", eta=-1.0), r"\beta\b"),
    # model strings
    "normal": (lambda: ContactModel(normal="hookean"), r"\bnormal\b"),
    "tangential": (lambda: ContactModel(kt=1.0, tangential="quadratic"), r"\btangential\b"),
    "damping": (lambda: ContactModel(damping="viscous"), r"\bdamping\b"),
    "relax method": (lambda: relax(tr.new_packing(16, 0.5, seed=0), HERTZ, method="newton"),
                     r"\bmethod\b"),
    # non-finite arrays and mismatched shapes in Packing
    "q nan": (lambda: _packing(q=_nan_at(_good()["q"])), r"\bq\b"),
    "v inf": (lambda: _packing(v=np.full((4, 3), math.inf)), r"\bv\b"),
    "diam nan": (lambda: _packing(diam=_nan_at(_good()["diam"])), r"\bdiam\b"),
    "mass <= 0": (lambda: _packing(mass=-_good()["mass"]), r"\bmass\b"),
    "inertia nan": (lambda: _packing(inertia=_nan_at(_good()["inertia"])), r"\binertia\b"),
    "L nan": (lambda: _packing(L=math.nan), r"\bL\b"),
    "L < 0": (lambda: _packing(L=-4.0), r"\bL\b"),
    "gamma inf": (lambda: tr.Packing(**_good(), gamma=math.inf), r"\bgamma\b"),
    "q shape": (lambda: _packing(q=np.zeros((4, 2))), r"\bq\b.*shape"),
    "v shape": (lambda: _packing(v=np.zeros((3, 3))), r"\bv\b.*shape"),
    "diam shape": (lambda: _packing(diam=np.ones(5)), r"\bdiam\b.*shape"),
    "mass shape": (lambda: _packing(mass=np.ones((4, 1))), r"\bmass\b.*shape"),
    "evaluate v shape": (lambda: tr.evaluate_forces(_packing(), HERTZ, v=np.zeros((4, 2))),
                         r"\bv\b.*shape"),
    "evaluate dq shape": (lambda: tr.evaluate_forces(_packing(), HERTZ, dq=np.zeros(12)),
                          r"\bdq\b.*shape"),
    "evaluate dq nan": (lambda: tr.evaluate_forces(_packing(), HERTZ,
                                                   dq=np.full((4, 3), math.nan)), r"\bdq\b"),
    "box too small": (lambda: tr.evaluate_forces(_packing(L=1.5), HERTZ), r"\bL\b"),
    "model type": (lambda: tr.evaluate_forces(_packing(), "hertz"), r"\bmodel\b"),
    # integrator arguments
    "dt 0": (lambda: tr.velocity_verlet(_packing(), HERTZ, 0.0, 10), r"\bdt\b.*> 0"),
    "dt < 0": (lambda: tr.velocity_verlet(_packing(), HERTZ, -0.01, 10), r"\bdt\b"),
    "dt nan": (lambda: tr.velocity_verlet(_packing(), HERTZ, math.nan, 10), r"\bdt\b"),
    "nsteps < 0": (lambda: tr.velocity_verlet(_packing(), HERTZ, 0.01, -1), r"\bnsteps\b"),
    "nsteps float": (lambda: tr.velocity_verlet(_packing(), HERTZ, 0.01, 2.5), r"\bnsteps\b"),
    "record_every": (lambda: tr.velocity_verlet(_packing(), HERTZ, 0.01, 5, record_every=-2),
                     r"\brecord_every\b"),
    "gamma_dot": (lambda: tr.velocity_verlet(_packing(), HERTZ, 0.01, 5, gamma_dot=math.inf),
                  r"\bgamma_dot\b"),
    "damped dt": (lambda: relax_damped(_packing(), tr.thesis_hertz(1e-2), dt=0.0), r"\bdt\b"),
    "fire tol 0": (lambda: tr.fire(_packing(), HERTZ, 0.0), r"\btol\b.*> 0"),
    "fire tol < 0": (lambda: tr.fire(_packing(), HERTZ, -1e-14), r"\btol\b"),
    "fire max_iter": (lambda: tr.fire(_packing(), HERTZ, 1e-14, max_iter=-5), r"\bmax_iter\b"),
    "compress tol": (lambda: compress(tr.new_packing(16, 0.5, seed=0), HERTZ, [0.6], tol=0.0),
                     r"\btol\b"),
    "fire dt_ini": (lambda: tr.FireParams(dt_ini=-1.0), r"\bdt_ini\b"),
    "step strain": (lambda: step_strain(_packing(), math.nan), r"\bdgamma\b"),
    "skin": (lambda: Contacts(skin=-0.1), r"\bskin\b"),
}


@pytest.mark.parametrize("name", list(CASES))
def test_bad_input_raises_value_error_naming_the_argument(name):
    fn, pattern = CASES[name]
    with pytest.raises(ValueError, match=pattern):
        fn()
