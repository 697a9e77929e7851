"""Analysis of any 2D disk packing: jamming, pressure, Z, frictional Jacobian, DOS, rigidity.

:func:`analyze` takes a :class:`~thesis_repro.Packing` or a file (LAMMPS data or dump, GSD; see
:mod:`thesis_repro.store.interchange`) and runs the package's own analysis on it:

1. **units**: lengths in the largest diameter d, masses in the mass m of a largest grain, the
   contact model's k_N = 1 (Sec. 3.2); velocities are dropped (a static analysis at q-dot = 0);
2. **force balance** |F~_i^alpha| < F_Th (Sec. 3.2; F_Th = 1e-14 by default), optionally after
   relaxing to it first (FIRE with tangential history, :func:`thesis_repro.protocols.prepare.relax`);
3. **jamming**: iterated rattler removal (App. D.1), the isostatic (Maxwell) count and the
   force-bearing test of :func:`thesis_repro.analysis.rigidity.jamming_check`; the coordination number
   Z is counted over the contacts whose normal force exceeds the force-balance noise
   100 F_Th — a packing relaxed to F_Th below jamming keeps many pairs overlapping by
   xi_N ~ F_Th^{2/3} ~ 5e-10 d, which carry no force above that noise (and the count over
   every overlapping pair is reported next to it);
4. **stress**: area fraction phi, virial pressure and shear stress
   (:func:`thesis_repro.analysis.matrices.stress_tensor`, Eq. 3.16);
5. **spectrum**: the frictional Jacobian J (Eq. 3.20) of the chosen contact model with the
   packing's tangential history, the eigenmodes of M^{-1} J of all coordinates that carry
   stiffness and of the backbone alone (rattlers removed with their contacts, App. D.1, as in
   Fig. D.1), the DOS on the thesis's logarithmic bins (Eq. 3.25), psi^T, psi^R
   (Eqs. 3.51-3.52) and p_n (Eq. D.1) per mode and binned;
6. **rigidity**: G = G_A + G_NA by the direct solve J u = b (Eq. 3.33, G_A of Eq. 3.42 from the
   kernel), the eigen-expansion of all modes (Eq. 3.40, Regions I/II at omega_c), and
   optionally the simulated G of Eq. (3.18) (step strain 1e-6 and relaxation);
7. **lambda_min**: the smallest non-zero eigenvalue of M^{-1} J (with and without rattlers),
   and for the harmonic model (linear tangential spring) that of the Hessian, Eq. (4.33)
   (:func:`thesis_repro.analysis.rigidity.lambda_min`).

Cost: two dense eigen-decompositions of size <= 3N (O(N^3); seconds at N = 1024).

With ``out`` a report folder gets ``summary.json`` (every number, the parameters, the input
file's SHA-256 and what it did not hold, and the package's provenance as in the result store),
``dos.csv``, ``modes.csv``, ``contacts.csv``, ``dos.png`` and ``packing.png``.

What cannot be analysed raises :class:`AnalysisError` with one line saying why: an unreadable
file, 3D data, a non-square box or one smaller than twice the largest diameter, a state that is
not force-balanced (without ``relax``), or one that is not jammed.  Any size distribution is
accepted: the contact laws of the package (Eqs. 3.7-3.8, 4.8-4.9) have no size-dependent
stiffness, so polydispersity needs nothing the model lacks.
"""
from __future__ import annotations

import csv
import io
import json
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from thesis_repro.kernel.model import ContactModel
from thesis_repro.kernel.packing import Packing

__all__ = ["AnalysisError", "Analysis", "analyze", "to_internal_units", "analysis_model",
           "MODELS"]

MODELS = ("hertz", "harmonic")


class AnalysisError(ValueError):
    """The packing cannot be analysed; the message is one line saying why.

    Parameters
    ----------
    message : str
        The reason, one line.
    numbers : dict, optional
        What was measured before the failure (e.g. the force-balance residual, the contact
        counts of an unjammed packing), kept as ``.numbers``; None otherwise.
    """

    def __init__(self, message, numbers=None):
        super().__init__(message)
        self.numbers = numbers


@dataclass
class Analysis:
    """Result of :func:`analyze`.

    Attributes
    ----------
    numbers : dict
        Everything written to summary.json (floats, ints, strings, lists), in internal units.
    packing : Packing
        The analysed packing in internal units (relaxed when asked).
    model : ContactModel
        The contact model used.
    spectrum : thesis_repro.analysis.modes.Spectrum
        Spectrum of all coordinates with stiffness.
    dos : dict of str -> ndarray
        Binned arrays: omega [1/t0], D [t0], psi_t, psi_r, p [dimensionless], and the same with
        suffix ``_nr`` without rattlers.
    spectrum_no_rattlers : thesis_repro.analysis.modes.Spectrum
        That of the backbone (rattlers removed with their contacts, App. D.1).
    files : dict of str -> Path
        Written paths.
    """

    numbers: dict
    packing: Packing
    model: ContactModel
    spectrum: object
    dos: dict
    spectrum_no_rattlers: object = None
    files: dict = field(default_factory=dict)


def analysis_model(model="hertz", kt: float = 1.0) -> ContactModel:
    """The elastic contact model of the analysis (no dissipation: it vanishes at q-dot = 0).

    ``"hertz"``: Hertz normal law k_N xi_N^{3/2} and Hertz-scaled tangential spring
    k_T xi_N^{1/2} xi_T (Eqs. 3.7-3.8, Chapter 3); ``"harmonic"``: Hooke normal law and linear
    tangential spring (Eqs. 4.8-4.9, Chapter 4); both with the projection of Eq. (3.9), no slip.
    A :class:`ContactModel` is passed through.

    Parameters
    ----------
    model : {"hertz", "harmonic"} or ContactModel
        Contact law, or a model passed through.
    kt : float
        k_T / k_N [dimensionless], >= 0 (0: frictionless).

    Returns
    -------
    ContactModel
    """
    if isinstance(model, ContactModel):
        return model
    if model not in MODELS:
        raise ValueError(f"model must be one of {MODELS} or a ContactModel, got {model!r}")
    return ContactModel(normal="hertz" if model == "hertz" else "hooke", kt=kt)


def to_internal_units(packing: Packing) -> tuple[Packing, dict]:
    """Copy of ``packing`` in the package's units: lengths / d_max, masses / m(d_max).

    Parameters
    ----------
    packing : Packing
        State in the file's units.

    Returns
    -------
    packing : Packing
        The copy (velocities zero, tangential histories scaled with the lengths) [d, m].
    units : dict
        ``{"length": d_max, "mass": m}`` in the input's units.
    """
    d0 = float(packing.diam.max())
    m0 = float(packing.mass[int(np.argmax(packing.diam))])
    p = packing.copy()
    if d0 != 1.0 or m0 != 1.0:
        p.q = p.q / d0
        p.diam = p.diam / d0
        p.L = p.L / d0
        p.mass = p.mass / m0
        p.inertia = p.inertia / (m0 * d0**2)
        p.contacts.xi = p.contacts.xi / d0
        if p.contacts.qref is not None:
            p.contacts.qref = None          # rebuilt at the scaled positions, histories kept
        p.contacts.skin = 0.3               # the package's Verlet skin [d]
    p.v[:] = 0.0
    return p, {"length": d0, "mass": m0}


def _fail(msg, numbers=None):
    raise AnalysisError(" ".join(str(msg).split()), numbers)


def analyze(source, model="hertz", *, kt: float = 1.0, relax: bool = False,
            tol: float | None = None, simulate: bool = False, dgamma: float = 1e-6,
            z_th: int = 2, out=None, format: str | None = None, frame: int = -1,
            max_iter: int = 2_000_000) -> Analysis:
    """Analyse a 2D disk packing (module docstring); optionally write a report folder.

    Parameters
    ----------
    source : Packing, str or Path
        A packing, or a LAMMPS data/dump or GSD file (:func:`thesis_repro.store.interchange.load`).
    model : {"hertz", "harmonic"} or ContactModel
        Contact model of the Jacobian (:func:`analysis_model`).
    kt : float
        k_T / k_N [dimensionless] (thesis: 1e-4 ... 10), ignored for a ContactModel.
    relax : bool
        Relax to |F~| < ``tol`` with the model (FIRE with tangential history) first.  Without
        it a state that is not force-balanced is an error.
    tol : float, optional
        F_Th [k_N d^{3/2} (Hertz) or k_N d (harmonic)]; default 1e-14 (Sec. 3.2).
    simulate : bool
        Also measure G by step strain ``dgamma`` and relaxation (Eq. 3.18).
    dgamma : float
        Step strain of the simulated G [dimensionless].
    z_th : int
        Rattler threshold Z_Th (App. D.1; thesis 2).
    out : str or Path, optional
        Report folder (created); nothing is written without it.
    format, frame
        Passed to :func:`thesis_repro.store.interchange.load` for a file.
    max_iter : int
        Iteration cap of every relaxation.

    Returns
    -------
    Analysis

    Raises
    ------
    AnalysisError
        One line: unreadable file, 3D, non-square or too small box, not force-balanced, not
        jammed, relaxation not converged.
    """
    from thesis_repro.store import interchange
    from thesis_repro.protocols.prepare import F_TH
    tol = F_TH if tol is None else float(tol)
    if not (math.isfinite(tol) and tol > 0):
        raise ValueError(f"tol must be finite and > 0, got {tol}")
    try:
        mdl = analysis_model(model, kt)
    except ValueError as exc:
        _fail(exc)
    src = {"kind": "packing"}
    assumptions = []
    if isinstance(source, Packing):
        raw = source
    else:
        try:
            imp = interchange.load(source, format=format, frame=frame)
        except interchange.InterchangeError as exc:
            _fail(exc)
        from thesis_repro.store.records import _sha256_file
        raw = imp.packing
        assumptions = list(imp.assumptions)
        src = {"kind": "file", "path": str(Path(source).resolve()), "format": imp.format,
               "sha256": _sha256_file(Path(source)), "frame": imp.frame, "step": imp.step,
               "tangential_history_from_file": imp.history}
    p, units = to_internal_units(raw)
    try:
        p.ensure_contacts()
    except ValueError as exc:
        _fail(exc)
    numbers = {"input": src, "assumptions": assumptions,
               "units": {"length_d_in_input_units": units["length"],
                         "mass_m_in_input_units": units["mass"],
                         "note": "results in internal units d = m = k_N = 1 (t0 = 1)"},
               "parameters": {"model": model if isinstance(model, str) else repr(model),
                              "kn": mdl.kn, "kt": mdl.kt, "normal": mdl.normal,
                              "tangential": mdl.tangential, "F_Th": tol, "z_th": z_th,
                              "relax": bool(relax), "simulate": bool(simulate),
                              "dgamma": dgamma if simulate else None},
               "N": p.n, "L": p.L, "gamma": p.gamma,
               "diameters": {"distinct": int(np.unique(p.diam).size),
                             "d_min": float(p.diam.min()), "d_max": float(p.diam.max())}}
    _force_balance(p, mdl, tol, relax, max_iter, numbers)
    contacts = _jamming(p, mdl, tol, z_th, numbers)
    _stress(p, mdl, numbers)
    spec, spec_nr, dos = _spectrum_and_rigidity(p, mdl, contacts, numbers)
    if simulate:
        _simulate(p, mdl, dgamma, tol, max_iter, numbers)
    _lambda_min(p, mdl, spec, spec_nr, numbers)
    res = Analysis(numbers, p, mdl, spec, dos, spec_nr)
    if out is not None:
        res.files = _write_report(Path(out), res, contacts)
    return res


# --- steps ---------------------------------------------------------------------------------------

def _force_balance(p, mdl, tol, relax, max_iter, numbers):
    from thesis_repro.protocols.prepare import relax as relax_fn
    from thesis_repro.protocols.prepare import residual
    r0 = residual(p, mdl)
    fb = {"residual_input": r0}
    numbers["force_balance"] = fb
    if relax:
        st = relax_fn(p, mdl, tol, method="fire", raise_on_failure=False, max_iter=max_iter)
        fb.update(relaxed=True, converged=bool(st.converged), iterations=int(st.iterations),
                  residual=float(st.residual))
        if not st.converged:
            _fail(f"relaxation to F_Th = {tol:.1e} did not converge: max |F~| = "
                  f"{st.residual:.3e} after {st.iterations} FIRE iterations (raise max_iter, "
                  f"or a looser --tol)", numbers)
    else:
        fb.update(relaxed=False, residual=r0)
        if not r0 < tol:
            _fail(f"not force-balanced: max |F~| = {r0:.3e} >= F_Th = {tol:.1e} (internal "
                  "units d = k_N = 1); relax first (--relax / relax=True) or give the "
                  "tolerance the packing was prepared to (--tol)", numbers)


def _jamming(p, mdl, tol, z_th, numbers):
    from thesis_repro.analysis.contacts import contact_geometry
    from thesis_repro.analysis.rattlers import find_rattlers
    from thesis_repro.analysis.rigidity import jamming_check
    ca = contact_geometry(p, mdl)
    floor = 100.0 * tol
    strong = ca.fn > floor
    rat_all = find_rattlers(p, z_th)
    rat = find_rattlers(p, z_th, pairs=(ca.i[strong], ca.j[strong]))
    back = ~rat.rattler
    nb = int(back.sum())
    inb = strong & back[ca.i] & back[ca.j]
    nc = int(inb.sum())
    if mdl.frictional:
        need = max(math.ceil((3 * nb - 2) / 2), 0)
        z_iso = 3.0 - 2.0 / nb if nb else 3.0
    else:
        need = max(2 * nb - 2, 0)
        z_iso = 4.0 - 4.0 / nb if nb else 4.0
    jc = jamming_check(p, mdl, z_th=z_th, tol=tol)
    n = p.n
    jam = {
        "jammed": bool(jc.jammed and nb > 0 and nc >= need),
        "force_floor": floor,
        "contacts_touching": int(ca.i.size),
        "contacts_force_bearing": int(strong.sum()),
        "Z_touching": 2.0 * ca.i.size / n,
        "Z": 2.0 * strong.sum() / n,
        "n_rattlers": int(rat.count), "rattler_passes": int(rat.passes),
        "n_rattlers_touching_count": int(rat_all.count),
        "n_backbone": nb, "contacts_backbone": nc,
        # touching rattler-backbone pairs (left out of the backbone spectrum with the
        # rattlers)
        "contacts_rattler_backbone": int(np.sum(rat.rattler[ca.i] != rat.rattler[ca.j])),
        "Z_backbone": 2.0 * nc / nb if nb else 0.0,
        "Z_iso": z_iso, "contacts_needed": need,
        "isostatic_count": "frictional" if mdl.frictional else "frictionless",
        "mean_normal_force": jc.mean_force,
        "jamming_check_message": jc.message,
    }
    numbers["jamming"] = jam
    if not jam["jammed"]:
        if jc.message:
            _fail(jc.message, numbers)
        _fail(f"packing (N = {n}, phi = {p.phi:.5f}) is not jammed: counting only contacts with "
              f"f_N > 100 F_Th = {floor:.1e}, the backbone has Z = {jam['Z_backbone']:.3f} < "
              f"Z_iso = {z_iso:.3f} ({nc} contacts, {need} needed on {nb} grains)", numbers)
    keep = rat.dof_mask()
    if not mdl.frictional:
        keep &= np.tile([True, True, False], n)
    return {"ca": ca, "strong": strong, "rattler": rat.rattler, "keep": keep}


def _stress(p, mdl, numbers):
    from thesis_repro.analysis.matrices import stress_tensor
    s = stress_tensor(p, mdl)
    numbers["phi"] = p.phi
    numbers["pressure"] = float(-0.5 * (s[0, 0] + s[1, 1]))
    numbers["sigma_xy"] = float(s[0, 1])
    numbers["stress_tensor"] = s.tolist()


def _binned(md, spec, n3, edges):
    inc = spec.included
    om = spec.omega[inc]
    return {"D": md.density_of_states(om, n3, edges),
            "psi_t": md.binned_average(om, spec.psi_t[inc], edges),
            "psi_r": md.binned_average(om, spec.psi_r[inc], edges),
            "p": md.binned_average(om, spec.p[inc], edges)}


def _spectrum_numbers(spec, warn):
    inc = spec.included
    om = spec.omega[inc]
    return {"modes": int(inc.size), "modes_included": int(inc.sum()),
            "zero_modes": int((~inc).sum()), "method": spec.method,
            "eig_residual": float(spec.residual), "asymmetry_J": float(spec.asymmetry),
            "max_imag_lambda": float(spec.max_imag),
            "omega_min": float(np.min(om)) if om.size else None,
            "omega_max": float(np.max(om)) if om.size else None,
            "mean_psi_r": float(np.mean(spec.psi_r[inc])) if om.size else None,
            "mean_p": float(np.mean(spec.p[inc])) if om.size else None,
            "warnings": warn}


def _spectrum_and_rigidity(p, mdl, contacts, numbers):
    """Two spectra, as in the thesis (Figs. 3.4-3.7 and D.1): of every coordinate that carries
    stiffness ("all modes") and of the backbone, the rattler grains removed with their
    contacts (App. D.1; :func:`thesis_repro.analysis.matrices.backbone_jacobian`, whose two
    translations are exact zero modes).  G by the
    direct solve and by the eigen-expansion uses all coordinates, the system that the
    simulated G of Eq. (3.18) relaxes."""
    from thesis_repro.analysis import modes as md
    from thesis_repro.analysis import rigidity as rg
    from thesis_repro.analysis.matrices import backbone_jacobian
    d = rg.derivatives(p, mdl, normal_part=False)
    J, b, s = d["J"], d["b"], d["s"]
    mass = p.gmass.ravel()
    a = abs(J)
    stiff = (np.asarray(a.sum(axis=1)).ravel() > 0) | (np.asarray(a.sum(axis=0)).ravel() > 0)
    spec, mo = md.spectrum(J, mass, keep=stiff, keep_vectors=True)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", md.UnjammedWarning)
        Jb = backbone_jacobian(p, mdl, contacts["rattler"])
        spec_nr, _ = md.spectrum(Jb, mass, keep=contacts["keep"], expected_zero_modes=2)
    warn = [" ".join(str(w.message).split()) for w in caught
            if issubclass(w.category, md.UnjammedWarning)]
    edges = md.log_bin_edges()
    n3 = 3 * p.n
    dos = {"omega_lo": edges[:-1], "omega_hi": edges[1:], "omega": md.bin_centers(edges)}
    dos.update(_binned(md, spec, n3, edges))
    dos.update({k + "_nr": v for k, v in _binned(md, spec_nr, n3, edges).items()})
    numbers["spectrum"] = _spectrum_numbers(spec, [])
    numbers["spectrum_no_rattlers"] = _spectrum_numbers(spec_nr, warn)
    idx = np.flatnonzero(stiff)
    er = rg.nonaffine_eigen(J[idx][:, idx], b[idx], s[idx], mass=mass[idx], modes=mo)
    GA = float(d["GA"])
    rig = {"G_A": GA, "G_NA_eigen": er.G_NA, "G_NA_region_I": er.G_I,
           "G_NA_region_II": er.G_II, "G_eigen": GA + er.G_NA, "omega_c": rg.OMEGA_C,
           "modes_excluded_eigen": er.n_excluded}
    try:
        lr = rg.linear_response(p, mdl, mass=mass, eigen=False, thesis=False, derivs=d)
        rig.update(G_NA=float(lr["GNA_direct"]), G=float(lr["G_direct"]),
                   residual_direct=float(lr["residual_direct"]), G_from="direct solve")
    except ValueError as exc:        # floppy rattlers: J singular beyond the translations
        rig.update(G_NA=er.G_NA, G=GA + er.G_NA, residual_direct=None,
                   G_from="eigen-expansion (direct solve: " + " ".join(str(exc).split()) + ")")
    numbers["rigidity"] = rig
    return spec, spec_nr, dos


def _simulate(p, mdl, dgamma, tol, max_iter, numbers):
    from thesis_repro.kernel.integrate import NotConvergedError
    from thesis_repro.protocols.shear import simulated_rigidity
    try:
        sim = simulated_rigidity(p, mdl, dgamma, tol=tol, max_iter=max_iter)
    except NotConvergedError as exc:
        numbers["simulation"] = {"error": " ".join(str(exc).split())}
        return
    g = numbers["rigidity"]["G"]
    numbers["simulation"] = {"G": sim.G, "dgamma": sim.dgamma, "G_A_step": sim.G_A_step,
                             "iterations": sim.iterations, "residual": sim.residual,
                             "contacts_changed": sim.contacts_changed,
                             "relative_difference_to_direct": (sim.G - g) / g if g else None}


def _lambda_min(p, mdl, spec, spec_nr, numbers):
    lam = spec.lam[spec.included]
    lam_nr = spec_nr.lam[spec_nr.included]
    out = {"lambda_min_MJ": float(np.min(lam)) if lam.size else None,
           "lambda_min_MJ_no_rattlers": float(np.min(lam_nr)) if lam_nr.size else None,
           "lambda_min_MJ_units": "1/t0^2 (smallest eigenvalue of M^-1 J above the zero-mode "
                                  "threshold 1e-12)"}
    if mdl.frictional and mdl.tangential != "linear":
        out["lambda_min_hessian"] = None
        out["lambda_min_hessian_note"] = ("the Hessian of Eq. (4.33) is defined for the linear "
                                          "tangential spring (harmonic model) only")
    else:
        from thesis_repro.analysis.rigidity import lambda_min
        try:
            out["lambda_min_hessian"] = lambda_min(p, mdl)
            out["lambda_min_hessian_units"] = ("k_N (Hessian of Eq. 4.33 on the coordinates of "
                                               "grains with contacts, contacts.active_dofs)")
        except (RuntimeError, ValueError) as exc:
            out["lambda_min_hessian"] = None
            out["lambda_min_hessian_note"] = " ".join(str(exc).split())
    numbers["lambda_min"] = out


# --- report ----------------------------------------------------------------------------------

def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        x = float(x)
        return x if math.isfinite(x) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def _csv_bytes(header, cols):
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for row in zip(*cols):
        w.writerow([repr(float(v)) if isinstance(v, (float, np.floating)) else v for v in row])
    return buf.getvalue().encode()


def _png_bytes(fig):
    import matplotlib.pyplot as plt
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return buf.getvalue()


def _write_report(out: Path, res: Analysis, contacts) -> dict:
    from thesis_repro.app.figures import new_figure
    from thesis_repro.kernel.atomic import write_bytes
    from thesis_repro.store.records import provenance
    out.mkdir(parents=True, exist_ok=True)
    files = {}

    def put(name, data):
        path = out / name
        write_bytes(path, data)
        files[name] = path

    p, spec, dos = res.packing, res.spectrum, res.dos
    keys = ("omega_lo", "omega_hi", "omega", "D", "psi_t", "psi_r", "p", "D_nr", "psi_t_nr",
            "psi_r_nr", "p_nr")
    put("dos.csv", _csv_bytes(["omega_lo", "omega_hi", "omega_center", "D", "psi_T", "psi_R",
                               "p", "D_no_rattlers", "psi_T_no_rattlers", "psi_R_no_rattlers",
                               "p_no_rattlers"], [dos[k] for k in keys]))
    put("modes.csv", _csv_bytes(["lambda", "omega", "included", "psi_T", "psi_R", "p"],
                                [spec.lam, spec.omega, spec.included.astype(int), spec.psi_t,
                                 spec.psi_r, spec.p]))
    ca, strong = contacts["ca"], contacts["strong"]
    put("contacts.csv", _csv_bytes(["i", "j", "xi_N", "f_N", "f_T_x", "f_T_y",
                                    "force_bearing"],
                                   [ca.i, ca.j, ca.xn, ca.fn, ca.ft[:, 0], ca.ft[:, 1],
                                    strong.astype(int)]))
    # DOS, psi and p_n against omega
    fig, ax = new_figure(1, 3, figsize=(11.0, 3.4))
    ok = dos["D"] > 0
    ax[0].loglog(dos["omega"][ok], dos["D"][ok], "o-", label="all modes, Eq. (3.25)")
    okn = dos["D_nr"] > 0
    ax[0].loglog(dos["omega"][okn], dos["D_nr"][okn], "^--", label="without rattlers (App. D.1)")
    ax[0].set_xlabel(r"$\omega\, t_0$")
    ax[0].set_ylabel(r"$D(\omega)\; [t_0]$")
    ax[0].legend()
    ax[1].semilogx(dos["omega"][ok], dos["psi_t"][ok], "o-", label=r"$\psi^T$ (Eq. 3.51)")
    ax[1].semilogx(dos["omega"][ok], dos["psi_r"][ok], "s-", label=r"$\psi^R$ (Eq. 3.52)")
    ax[1].set_xlabel(r"$\omega\, t_0$")
    ax[1].set_ylabel("participation fraction")
    ax[1].legend()
    ax[2].semilogx(dos["omega"][ok], dos["p"][ok], "o-", label=r"$p_n$ (Eq. D.1)")
    ax[2].set_xlabel(r"$\omega\, t_0$")
    ax[2].set_ylabel("participation ratio")
    ax[2].legend()
    n = res.numbers
    fig.suptitle(f"N = {p.n}, phi = {p.phi:.4f}, {res.model.normal}, k_T/k_N = {res.model.kt:g}",
                 fontsize=9)
    fig.tight_layout()
    put("dos.png", _png_bytes(fig))
    # the packing: backbone and rattlers, force-bearing contacts with width ~ f_N
    from matplotlib.collections import LineCollection, PatchCollection
    from matplotlib.patches import Circle
    fig, ax = new_figure(figsize=(5.2, 5.6))
    x, _ = _folded(p)
    rat = contacts["rattler"]
    pats = [Circle((x[k, 0], x[k, 1]), 0.5 * p.diam[k]) for k in range(p.n)]
    col = PatchCollection(pats, facecolor=np.where(rat, "0.85", "tab:blue").tolist(),
                          edgecolor="0.3", linewidth=0.3, alpha=0.6)
    ax.add_collection(col)
    if strong.any():
        i = ca.i[strong]
        seg = np.stack([x[i], x[i] - np.stack([ca.rx[strong], ca.ry[strong]], axis=1)], axis=1)
        fn = ca.fn[strong]
        lc = LineCollection(seg, linewidths=0.3 + 2.5 * fn / fn.max(), colors="tab:red",
                            label="force-bearing contact (width ~ f_N)")
        ax.add_collection(lc)
    ax.plot([], [], "o", color="tab:blue", alpha=0.6, label="backbone")
    ax.plot([], [], "o", color="0.85", label="rattler")
    off = p.offset
    L = p.L
    ax.plot([0, L, L + off, off, 0], [0, 0, L, L, 0], "k-", lw=0.8, label="Lees-Edwards cell")
    ax.set_aspect("equal")
    ax.set_xlim(min(0, off) - 1, L + max(0, off) + 1)
    ax.set_ylim(-1, L + 1)
    ax.set_xlabel("x [d]")
    ax.set_ylabel("y [d]")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=2, fontsize=6)
    ax.set_title(f"Z = {n['jamming']['Z']:.3f}, {n['jamming']['n_rattlers']} rattlers, "
                 f"P = {n['pressure']:.3g}", fontsize=9)
    fig.tight_layout()
    put("packing.png", _png_bytes(fig))
    summary = dict(res.numbers)
    summary["provenance"] = provenance()
    summary["files"] = sorted(list(files) + ["summary.json"])
    put("summary.json", json.dumps(_jsonable(summary), indent=2, allow_nan=False).encode())
    return files


def _folded(p):
    from thesis_repro.store.interchange import fold_into_cell
    return fold_into_cell(p.q, p.L, p.offset)
