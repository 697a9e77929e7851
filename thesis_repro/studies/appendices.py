"""The appendices' computations as study calls: one function per figure or table of
``chapters/app*.py``, so that a chapter is prose, a call and a plot.

Each function takes the scale (or a state) and returns plain arrays and numbers; what it stores
goes through the store (the Chapter-4 runs of :mod:`thesis_repro.studies.ch4_aqs` it starts from are
records).  Checks that are tests (asymmetry, finite differences, relabelling, periodicity) are
measured here and asserted in ``tests/`` and ``validation/``; the appendix chapters print them.
"""
from __future__ import annotations

import numpy as np

from thesis_repro.analysis.contacts import contact_geometry, err_f1
from thesis_repro.analysis.fd import block_errors, fd_error_bound, jacobian_fd
from thesis_repro.analysis.printed import (
    thesis_affine, thesis_jtilde, thesis_nonaffine, thesis_theta, thesis_xi)
from thesis_repro.studies import ch4_aqs as runs
from thesis_repro.analysis.matrices import hessian, jacobian
from thesis_repro.kernel.geometry import pair_separation
from thesis_repro.protocols.prepare import step_strain
from thesis_repro.protocols.shear import simulated_rigidity

#: App. H.2: finite-difference step of the force kernel [d] (FD error < 1e-9 k_N,
#: tests/test_hessian.py)
H_FD = 1e-5


def image_types(p):
    """Contact geometry of ``p`` and, per touching pair, its image type.

    Parameters
    ----------
    p : Packing
        The state.

    Returns
    -------
    g : ContactGeometry
        :func:`thesis_repro.analysis.contacts.contact_geometry` of ``p``.
    ty : ndarray of int, shape (pairs,)
        0 inside the box, 1 through an x image only (Eq. H.22), 2 through the sheared y image
        (Eq. H.26).
    """
    g = contact_geometry(p)
    raw = p.q[g.i, 0] - p.q[g.j, 0]
    ty = np.where(g.k != 0, 2, np.where(np.abs(raw - g.rx) > 1e-9, 1, 0))
    return g, ty


def project_history(p) -> None:
    """Project the tangential history onto the contact tangent, in place.

    xi_T <- xi_T - (xi_T . n) n on every listed pair (one evaluation of the projecting kernel
    does the same, Eq. 4.10), so that the no-projection kernel Jacobian equals the Hessian
    (App. I).  Modifies ``p`` in place.

    Parameters
    ----------
    p : Packing
        The state whose contact list's ``xi`` is projected.
    """
    c = p.contacts
    rx, ry, _ = pair_separation(p.q, c.pi, c.pj, p.L, p.gamma)
    r = np.hypot(rx, ry)
    nx, ny = rx / r, ry / r
    xn = c.xi[:, 0] * nx + c.xi[:, 1] * ny
    c.xi[:, 0] -= xn * nx
    c.xi[:, 1] -= xn * ny


def _relabelled(p, j, k):
    """Copy of ``p`` with grain ``j`` moved onto its sheared y image ``k`` (x -= k gamma L,
    y -= k L); the neighbour list's reference positions are dropped so it is rebuilt."""
    w = p.copy()
    w.q[j, 0] -= k * w.offset
    w.q[j, 1] -= k * w.L
    w.contacts.qref = None
    return w


def hessian_image_checks(p, model, label: str) -> dict:
    """App. H.2 measured on one state: symmetry, FD agreement, relabelling and periodicity.

    Parameters
    ----------
    p : Packing
        The state.
    model : ContactModel
        The contact model of the Hessian (Eq. 4.20); FD uses it without the projection.
    label : str
        Name of the state, copied into the result.

    Returns
    -------
    dict
        ``label``, ``gamma``, the number of ``pairs`` (``x_image``, ``y_image``),
        ``asym_all`` = max |H - H^T| and ``asym_image`` (blocks of image pairs only) [k_N],
        ``fd_err`` = max |H - J_fd| on the columns of grains in image pairs [k_N] (kernel without
        the projection, step :data:`H_FD`), ``err_f1`` (Eq. F.1 of that kernel), ``fd_columns``,
        ``relabel`` = max |H(relabelled) - H| after moving a grain of an image pair onto its image,
        and ``period`` = max |H(gamma + 1) - H(gamma)| [k_N].
    """
    m_noproj = model.with_(projection=False)
    g, ty = image_types(p)
    H = hessian(p, model).toarray()

    def block_asym(i, j):
        return np.abs(H[3 * i:3 * i + 3, 3 * j:3 * j + 3] - H[3 * j:3 * j + 3, 3 * i:3 * i + 3].T).max()

    img = np.flatnonzero(ty > 0)
    asym_img = max((block_asym(g.i[c], g.j[c]) for c in img), default=0.0)
    grains = np.unique(np.r_[g.i[img], g.j[img]])
    dofs = (3 * grains[:, None] + np.arange(3)).ravel()
    err_fd = err_f1(p, m_noproj)
    Jfd = jacobian_fd(p, m_noproj, H_FD, dofs=dofs)
    fd = np.abs(H[:, dofs] - Jfd).max()
    # relabel: move grain j of the first y-image pair (or x-image pair) onto its image
    q = p.copy()
    c = img[np.argmax(ty[img])] if img.size else None
    if c is not None:
        j = g.j[c]
        if ty[c] == 2:
            q.q[j, 0] -= g.k[c] * p.offset
            q.q[j, 1] -= g.k[c] * p.L
        else:
            q.q[j, 0] += np.round((q.q[g.i[c], 0] - q.q[j, 0] - g.rx[c]) / p.L) * p.L
        q.contacts.qref = None
    relabel = abs(hessian(q, model) - hessian(p, model)).max()
    r = p.copy()
    r.gamma += 1.0
    r.contacts.qref = None
    period = abs(hessian(r, model) - hessian(p, model)).max()
    return dict(label=label, gamma=p.gamma, pairs=len(ty), x_image=int(np.sum(ty == 1)),
                y_image=int(np.sum(ty == 2)), asym_all=np.abs(H - H.T).max(),
                asym_image=asym_img, fd_err=fd, err_f1=err_fd, fd_columns=len(dofs),
                relabel=relabel, period=period)


def lees_edwards_hessian(scale: str = "quick"):
    """App. H.2 on the final FB state of the Chapter-4 run and on sheared copies.

    The same configuration is affinely sheared (unrelaxed, xi_T projected,
    :func:`project_history`) to gamma = 0.25 and 0.5.

    Parameters
    ----------
    scale : str
        ``"quick"`` or ``"paper"``.

    Returns
    -------
    meta : dict
        N, samples, scale, seed, phi, kt of the run.
    rows : list of dict
        One :func:`hessian_image_checks` row per state.
    """
    spec = runs.quick_spec(scale)
    model = runs.model_for("harmonic")
    base = runs.coarse_run("harmonic", spec.n, spec.seed, spec.gamma_max).packing
    rows = [hessian_image_checks(base, model, "FB state")]
    for gam in (0.25, 0.5):
        q = base.copy()
        step_strain(q, gam - q.gamma)     # affine: x += dgamma y, offset += dgamma L, xi_T kept
        q.ensure_contacts()
        project_history(q)
        rows.append(hessian_image_checks(q, model, f"affine to {gam}"))
    meta = dict(N=spec.n, samples=1, scale=scale, seed=spec.seed, phi=0.90, kt=1.0)
    return meta, rows


def image_pair_block(scale: str = "quick", half_width: float = 0.01, points: int = 21) -> dict:
    """Fig. H.2: the Hessian block H_ij of a pair touching through the sheared y image.

    The first such pair (Eq. H.26) under affine shear gamma_0 +- ``half_width`` (unrelaxed), and
    the same block with grain j relabelled onto its image (an interior pair).

    Parameters
    ----------
    scale : str
        ``"quick"`` or ``"paper"``.
    half_width : float
        Half width of the strain window around the FB state's strain [dimensionless].
    points : int
        Number of strains in the window.

    Returns
    -------
    dict
        ``gamma`` (points,) [dimensionless], ``el`` and ``el_relabelled`` (points, 4): the xx, xy,
        yy, xl elements [k_N]; ``asym``: max |H_ij - H_ji^T| per point [k_N]; the pair ``i``,
        ``j`` and image ``k``.
    """
    spec = runs.quick_spec(scale)
    model = runs.model_for("harmonic")
    base = runs.coarse_run("harmonic", spec.n, spec.seed, spec.gamma_max).packing
    g, ty = image_types(base)
    c = int(np.flatnonzero(ty == 2)[0])
    i, j, k = int(g.i[c]), int(g.j[c]), int(g.k[c])
    gam = base.gamma + np.linspace(-half_width, half_width, points)
    el, el_rel, sym = [], [], []
    for gg in gam:
        q = base.copy()
        step_strain(q, gg - q.gamma)
        q.ensure_contacts()
        H = hessian(q, model).toarray()
        B, Bt = H[3 * i:3 * i + 3, 3 * j:3 * j + 3], H[3 * j:3 * j + 3, 3 * i:3 * i + 3].T
        Hw = hessian(_relabelled(q, j, k), model).toarray()
        Bw = Hw[3 * i:3 * i + 3, 3 * j:3 * j + 3]
        el.append([B[0, 0], B[0, 1], B[1, 1], B[0, 2]])
        el_rel.append([Bw[0, 0], Bw[0, 1], Bw[1, 1], Bw[0, 2]])
        sym.append(np.abs(B - Bt).max())
    return dict(gamma=gam, el=np.array(el), el_relabelled=np.array(el_rel), asym=np.array(sym),
                i=i, j=j, k=k)


# ---------------------------------------------------------------------------------------------
# App. A: zero modes of the Jacobian

#: App. A: sizes per scale (compression increment Phi of the preparation)
APPA_PARAMS = {"quick": dict(N=64, phi=0.86, seeds=[1], increment=1e-2),
               "paper": dict(N=1024, phi=0.86, seeds=[1, 2, 3], increment=1e-4)}
APPA_KTS = [1e-8, 1e-4, 1e-2, 1.0, 10.0]
_EPS = np.finfo(float).eps


def zero_mode_states(scale: str = "quick"):
    """App. A's force-balanced Hertz packings.

    Per seed the state with xi_T = 0, after a step strain 1e-3 (xi_T != 0) and at gamma = 0.1
    (pairs across sheared images), FIRE to 1e-12.  The states are one record of the store.

    Parameters
    ----------
    scale : str
        ``"quick"`` or ``"paper"`` (:data:`APPA_PARAMS`).

    Returns
    -------
    params : dict
        The sizes of the scale (:data:`APPA_PARAMS`).
    prep_model : ContactModel
        The Hertz model of the preparation (k_T/k_N = 1e-2, no dashpots).
    states : list of (str, Packing)
        The labelled states.
    """
    from thesis_repro.analysis import matrices as mx
    from thesis_repro.store.cached import cached
    from thesis_repro.kernel.model import ContactModel
    from thesis_repro.protocols.prepare import prepare, relax

    params = APPA_PARAMS[scale]
    prep_model = ContactModel(normal="hertz", kt=1e-2)     # no dashpots: FIRE relaxations

    def build():
        states = []
        for seed in params["seeds"]:
            p = prepare(params["N"], [params["phi"]], prep_model, seed=seed,
                        increment=params["increment"])[params["phi"]]
            states.append((f"seed {seed}, xi_T = 0", p))
            q = p.copy()
            step_strain(q, 1e-3)
            relax(q, prep_model, 1e-12, method="fire")
            states.append((f"seed {seed}, after step 1e-3 (xi_T != 0)", q))
            s = p.copy()
            step_strain(s, 0.1)
            relax(s, prep_model, 1e-12, method="fire")
            ncross = int(np.sum(mx.contact_geometry(s, prep_model).k != 0))
            states.append((f"seed {seed}, gamma = 0.1 ({ncross} contacts across images)", s))
        return states

    states = cached("appA_states", {"scale": scale, "params": params, "model": prep_model,
                                    "relax_tol": 1e-12}, build)
    return params, prep_model, states


def translation_residuals(states, kts=APPA_KTS):
    """Residuals of the uniform translations under J (Eq. A.7 and its left counterpart).

    Parameters
    ----------
    states : list of (str, Packing)
        Labelled states (:func:`zero_mode_states`).
    kts : sequence of float
        Values of k_T/k_N of the Hertz model [dimensionless].

    Returns
    -------
    list of tuple
        Rows ``(label, kt, |J e_x|, |J e_y|, |e_x^T J|, |e_y^T J|)`` of max-norm residuals
        relative to max |J| [dimensionless].
    """
    from thesis_repro.analysis import matrices as mx
    from thesis_repro.kernel.model import ContactModel
    rows = []
    for label, p in states:
        ex = np.tile([1.0, 0.0, 0.0], p.n)
        ey = np.tile([0.0, 1.0, 0.0], p.n)
        for kt in kts:
            J = mx.jacobian(p, ContactModel(normal="hertz", kt=kt))
            s = abs(J).max()
            rows.append((label, kt, np.abs(J @ ex).max() / s, np.abs(J @ ey).max() / s,
                         np.abs(J.T @ ex).max() / s, np.abs(J.T @ ey).max() / s))
    return rows


def nullity(J, rel: float = 100 * _EPS):
    """Number of singular values of J below ``rel`` sigma_max and the first one above it.

    Parameters
    ----------
    J : sparse matrix
        The Jacobian.
    rel : float
        Threshold relative to sigma_max [dimensionless].

    Returns
    -------
    k : int
        The measured nullity.
    splus : float
        The smallest singular value above the threshold, relative to sigma_max [dimensionless].
    """
    s = np.linalg.svd(J.toarray(), compute_uv=False)
    k = int(np.sum(s < rel * s[0]))
    return k, s[-k - 1] / s[0]


def nullity_table(states, prep_model, kts=(0.0, 1e-4, 1e-2, 1.0)):
    """Measured against predicted nullity of J per state and k_T/k_N.

    The predicted nullity is 2 translations + 3 per contact-less grain + 1 per single-contact
    grain; frictionless: 2 + N spins + 2 per contact-less grain + 1 per single-contact grain.

    Parameters
    ----------
    states : list of (str, Packing)
        Labelled states (:func:`zero_mode_states`).
    prep_model : ContactModel
        The model whose contact geometry counts the contacts.
    kts : sequence of float
        Values of k_T/k_N of the Hertz Jacobian [dimensionless].

    Returns
    -------
    list of dict
        Per (state, kt): ``label``, ``kt``, ``nullity``, ``predicted``, the counts ``z0`` and
        ``z1`` of grains with z = 0 and z = 1, ``splus`` = sigma_+ / sigma_max, ``spin`` the
        residual |J w| / (|J| |w|) of a uniform spin, and ``xn_min`` the weakest xi_N [d].
    """
    from thesis_repro.analysis import matrices as mx
    from thesis_repro.kernel.model import ContactModel
    rows = []
    for label, p in states:
        ca = mx.contact_geometry(p, prep_model)
        z = np.bincount(np.concatenate([ca.i, ca.j]), minlength=p.n)
        n0, n1 = int(np.sum(z == 0)), int(np.sum(z == 1))
        spin = np.zeros((p.n, 3))
        spin[:, 2] = 0.5 * p.diam               # delta theta = 1 for every grain
        for kt in kts:
            J = mx.jacobian(p, ContactModel(normal="hertz", kt=kt))
            k, splus = nullity(J)
            pred = 2 + p.n + 2 * n0 + n1 if kt == 0 else 2 + 3 * n0 + n1
            sr = np.abs(J @ spin.ravel()).max() / (abs(J).max() * np.abs(spin).max())
            rows.append(dict(label=label, kt=kt, nullity=k, predicted=pred, z0=n0, z1=n1,
                             splus=splus, spin=sr, xn_min=float(ca.xn.min())))
    return rows


# ---------------------------------------------------------------------------------------------
# App. B: the printed Hertzian Jacobian against the kernel's finite differences

APPB_PARAMS = {"quick": dict(N=32, phi=0.86, seed=1, increment=1e-2),
               "paper": dict(N=128, phi=0.86, seed=1, increment=1e-4)}
#: App. B: central-difference step of the reference Jacobian [d]
APPB_H = 1e-7
#: App. B: a printed element "does not reproduce" above this relative error (FD level ~1e-8)
APPB_THRESH = 1e-6


def appb_states(scale: str = "quick") -> dict:
    """App. B's states: the FB packing and the packing after a step strain.

    The FB packing with xi_T = 0 and the packing after a step strain 1e-3 relaxed (FIRE, 1e-12)
    with and without the projection of Eq. (3.9).  Packing and strained states are records of
    the store.

    Parameters
    ----------
    scale : str
        ``"quick"`` or ``"paper"`` (:data:`APPB_PARAMS`).

    Returns
    -------
    dict
        ``{label: (Packing, ContactModel)}``.
    """
    from thesis_repro.store.cached import cached
    from thesis_repro.kernel.model import ContactModel
    from thesis_repro.protocols.prepare import prepare, relax

    params = APPB_PARAMS[scale]
    thesis = ContactModel(normal="hertz", kt=1.0)                 # projection on (Eq. 3.9)
    noproj = thesis.with_(projection=False)                       # App. B's own choice (B.3)
    p0 = cached("appB_packing", {"scale": scale, "params": params,
                                 "model": thesis.with_(kt=1e-2)},
                lambda: prepare(params["N"], [params["phi"]], thesis.with_(kt=1e-2),
                                seed=params["seed"], increment=params["increment"])[params["phi"]])
    p0.contacts.xi[:] = 0.0   # the FB state without tangential history

    def strained(model):
        q = p0.copy()
        step_strain(q, 1e-3)
        relax(q, model, 1e-12, method="fire")
        return q

    def stored(model):
        return cached("appB_strained", {"scale": scale, "params": params, "model": model,
                                        "dgamma": 1e-3, "tol": 1e-12}, strained, model)

    return {"xi_T = 0": (p0, thesis),
            "xi_T != 0, projection on": (stored(thesis), thesis),
            "xi_T != 0, projection off": (stored(noproj), noproj)}


def contact_summary(p, model) -> dict:
    """Number of contacts and ranges of xi_N and xi_T of a state.

    Parameters
    ----------
    p : Packing
        The state.
    model : ContactModel
        The model of the contact geometry.

    Returns
    -------
    dict
        ``contacts``, ``xn_min`` and ``xn_max`` (range of xi_N) [d], ``xi_t`` = max |xi_T| [d] and
        ``xi_n`` = max |xi_T . n| [d].
    """
    from thesis_repro.analysis import matrices as mx
    ca = mx.contact_geometry(p, model)
    return dict(contacts=len(ca.r), xn_min=float(ca.xn.min()), xn_max=float(ca.xn.max()),
                xi_t=float(np.hypot(*ca.e0.T).max()),
                xi_n=float(np.abs(np.sum(ca.xi * ca.n, axis=1)).max()))


def _appb_table(p, model, part):
    from thesis_repro.analysis import printed as ab, matrices as mx
    m = model.with_(kt=0.0) if part == "N" else model.with_(kn=1e-10 * model.kt)
    Jf = jacobian_fd(p, m, h=APPB_H)
    bound = fd_error_bound(p, m, h=APPB_H) / np.abs(Jf).max()
    cands = {"printed (t literal)": ab.printed_jacobian(p, m, "literal"),
             "printed (t -> +xi)": ab.printed_jacobian(p, m, "plus"),
             "corrected": mx.jacobian(p, m)}
    return {k: block_errors(J, Jf) for k, J in cands.items()}, bound


def appb_block_errors(scale: str, states: dict) -> dict:
    """Block errors of the candidate Jacobians against the FD Jacobian.

    For part 'N' (frictionless model) and 'T' (normal stiffness 1e-10 k_T), per candidate J
    (printed with t literal, printed with t -> +xi, the corrected analytic J); one record of the
    store per (state, part).

    Parameters
    ----------
    scale : str
        ``"quick"`` or ``"paper"`` (:data:`APPB_PARAMS`, part of the record key).
    states : dict
        ``{label: (Packing, ContactModel)}`` of :func:`appb_states`.

    Returns
    -------
    dict
        ``{(state, part): (errors, fd_bound)}``: ``errors`` maps each candidate to its
        :func:`thesis_repro.analysis.fd.block_errors`; ``fd_bound`` is the FD error bound relative
        to max |J_fd| [dimensionless].
    """
    from thesis_repro.store.cached import cached
    params = APPB_PARAMS[scale]
    out = {}
    for name, (p, m) in states.items():
        for part in ("N", "T"):
            out[(name, part)] = cached("appB_table", {"scale": scale, "params": params,
                                                      "state": name, "part": part, "h": APPB_H,
                                                      "model": m}, _appb_table, p, m, part)
    return out


def appb_table_lines(errs: dict, part: str) -> list[str]:
    """The printed table of one (state, part).

    Parameters
    ----------
    errs : dict
        Candidate -> block errors (the first element of an :func:`appb_block_errors` value).
    part : str
        ``'N'`` or ``'T'``: which equation numbers label the rows.

    Returns
    -------
    list of str
        Header and one line per block: equation, block, relative error per candidate ('0 (both)'
        where the element is zero in the FD Jacobian and in the formula).
    """
    from thesis_repro.analysis import printed as ab
    lines = [f"{'eq.':>6s} {'block':>6s} " + " ".join(f"{k:>20s}" for k in errs)]
    for kind, eqs in (("ij", ab.OFFDIAG_EQ), ("ii", ab.DIAG_EQ)):
        for blk, (eN, eT) in eqs.items():
            ref = errs["corrected"][(kind, blk)][1]
            if ref == 0 and all(e[(kind, blk)][0] == 0 for e in errs.values()):
                cells = ["0 (both)".rjust(20)] * len(errs)
            else:
                scale = ref if ref > 0 else 1.0
                cells = [f"{e[(kind, blk)][0] / scale:20.1e}" for e in errs.values()]
            lines.append(f"{eN if part == 'N' else eT:>6s} {kind + ':' + blk:>6s} "
                         + " ".join(cells))
    return lines


def appb_misprints(results: dict, thresh: float = APPB_THRESH):
    """The printed equations that do not reproduce, and the worst error of the corrected J.

    Parameters
    ----------
    results : dict
        :func:`appb_block_errors`.
    thresh : float
        Relative block error above which a printed reading does not reproduce [dimensionless].

    Returns
    -------
    wrong : dict
        Per printed equation (sorted by number) the list of (state, block, error literal, error
        +xi, error corrected) where a printed reading exceeds ``thresh``.
    worst_corrected : float
        The worst relative block error of the corrected J over all states [dimensionless].
    """
    from thesis_repro.analysis import printed as ab
    wrong = {}
    for (name, part), (errs, _) in results.items():
        for kind, eqs in (("ij", ab.OFFDIAG_EQ), ("ii", ab.DIAG_EQ)):
            for blk, (eN, eT) in eqs.items():
                eq = eN if part == "N" else eT
                d, ref = errs["printed (t literal)"][(kind, blk)]
                dp, _ = errs["printed (t -> +xi)"][(kind, blk)]
                dc, _ = errs["corrected"][(kind, blk)]
                scale = ref if ref > 0 else 1.0
                if d / scale > thresh or dp / scale > thresh:
                    wrong.setdefault(eq, []).append((name, kind + ":" + blk, d / scale,
                                                     dp / scale, dc / scale))
    worst = max(e["corrected"][k][0] / max(e["corrected"][k][1], 1e-300)
                for e, _ in results.values() for k in e["corrected"] if e["corrected"][k][1] > 0)
    return dict(sorted(wrong.items(), key=lambda kv: int(kv[0].split(".")[1]))), worst


# ---------------------------------------------------------------------------------------------
# App. C: the derivation of the rigidity, step by step

#: columns of :func:`rigidity_derivation_checks` rows
APPC_COLUMNS = ("kt", "res_J", "res_J339", "res_JC", "xi_b", "theta_J", "theta_Jt", "GA_ratio",
                "GNA_sim", "GNA_direct", "GNA_eigen", "GNA_J339", "GNA_JC")


def rigidity_derivation_checks(scale: str = "quick"):
    """App. C's steps measured on the first Chapter-3 packing at the densest phi, per k_T/k_N.

    ``rows`` has the columns :data:`APPC_COLUMNS`: the residual of Eq. (C.14)
    |K u_sim - Xi| / |Xi| with K = J, the printed J~ (3.38–3.39) and the J~ of App. C
    (C.8–C.10); |Xi - b| / |b|; Theta(J) and Theta(J~) against -L^2 ds/dq; G_A of Eq. (3.42) over
    G_A; and G_NA [G*] of the simulation (step 1e-6), the direct solve, the eigen-expansion and
    the two printed J~.  One record of the store (unit ``appC_rows``).

    Parameters
    ----------
    scale : str
        ``"quick"`` or ``"paper"`` (the Chapter-3 parameters).

    Returns
    -------
    meta : dict
        N, samples, scale, phi.
    rows : ndarray, shape (len(kts), len(APPC_COLUMNS))
        The measured columns.
    """
    from thesis_repro.studies import ch3_spectra as ch3
    from thesis_repro.analysis import rigidity as rg
    from thesis_repro.store.cached import cached
    from thesis_repro.kernel.model import thesis_hertz

    P = ch3.parameters(scale)
    phi = max(P["phis"])
    packs = ch3.prepare_packings(P["n"], P["phis"], P["seeds"][:1], increment=P["increment"],
                                 tol_intermediate=P["tol_intermediate"])
    p = ch3.with_friction(packs[(P["seeds"][0], phi)])
    mass = p.gmass.ravel()

    def measure_rows():
        rows = []
        for kt in P["kts"]:
            m = thesis_hertz(kt)
            d = rg.derivatives(p, m)
            sim = simulated_rigidity(p, m, 1e-6)
            u_sim = rg._translation_project(sim.u_na, np.arange(3 * p.n), mass)
            J = d["J"].toarray()
            Xi = thesis_xi(d["JN"], p)
            nb = np.linalg.norm(d["b"])
            res_J = np.linalg.norm(J @ u_sim - d["b"]) / nb
            res_339 = np.linalg.norm(thesis_jtilde(J, p.n, "3.39") @ u_sim - Xi) / nb
            res_C = np.linalg.norm(thesis_jtilde(J, p.n, "C") @ u_sim - Xi) / nb
            xi_b = np.abs(Xi - d["b"]).max() / np.abs(d["b"]).max()
            th_J = np.abs(-thesis_theta(J, p) / p.L ** 2 - d["s"]).max() / np.abs(d["s"]).max()
            th_t = np.abs(-thesis_theta(thesis_jtilde(J, p.n, "3.39"), p) / p.L ** 2
                          - d["s"]).max() / np.abs(d["s"]).max()
            ga = thesis_affine(d["JN"], p) / d["GA"]
            dr = rg.nonaffine_direct(d["J"], d["b"], d["s"], mass=mass)
            er = rg.nonaffine_eigen(d["J"], d["b"], d["s"], mass=mass)
            t339, _ = thesis_nonaffine(d["J"], d["JN"], p, variant="3.39")
            tC, _ = thesis_nonaffine(d["J"], d["JN"], p, variant="C")
            rows.append((kt, res_J, res_339, res_C, xi_b, th_J, th_t, ga, sim.G - d["GA"],
                         dr.G_NA, er.G_NA, t339.G_NA, tC.G_NA))
        return np.array(rows)

    rows = cached("appC_rows", {**ch3.sample_params(P["n"], phi, 0.0, P["seeds"][0], {},
                                                     P["increment"], P["tol_intermediate"],
                                                     P["phis"]),
                                "kts": list(P["kts"]), "dgamma": 1e-6}, measure_rows)
    return dict(N=p.n, samples=1, scale=scale, phi=phi), rows


# ---------------------------------------------------------------------------------------------
# App. F: the normal component of the integrated tangential displacement (Err, Eq. F.1)

def err_runs(scale: str = "quick"):
    """The two AQS runs of App. F.

    The harmonic model without the projection of Eq. (4.10) (to ``spec.err_gamma_max``) and the
    Chapter-4 model with it; records of the store (the unprojected one without its event
    states, :func:`thesis_repro.studies.ch4_aqs.run_without_states`; the projected one
    :func:`thesis_repro.studies.ch4_aqs.coarse_run`).

    Parameters
    ----------
    scale : str
        ``"quick"`` or ``"paper"``.

    Returns
    -------
    spec : QuickSpec
        The Chapter-4 run parameters of the scale.
    noproj, proj : AQSResult
        The unprojected run (records, final packing, event scalars) and the projected run.
    """
    spec = runs.quick_spec(scale)
    noproj = runs.run_without_states("harmonic_noproj", spec.n, spec.seed, spec.err_gamma_max)
    proj = runs.coarse_run("harmonic", spec.n, spec.seed, spec.gamma_max)
    return spec, noproj, proj


def err_summary(R: dict, bound: float = 3e-16) -> dict:
    """Summary of Err (Eq. F.1) over a run's records.

    Parameters
    ----------
    R : dict
        A run's records with arrays ``gamma`` and ``err``.
    bound : float
        The Err level that counts as exceeded [dimensionless].

    Returns
    -------
    dict
        ``max`` Err over the records, ``first`` = Err at gamma = 0, ``exceeds`` the first strain
        with Err > ``bound`` (None if never) and ``gamma_end`` the last strain [dimensionless].
    """
    e = R["err"]
    return dict(gamma_end=float(R["gamma"][-1]), max=float(np.nanmax(e)), first=float(e[0]),
                exceeds=float(R["gamma"][np.argmax(e > bound)]) if np.any(e > bound) else None)


def err_against_rotation(spec, noproj) -> dict:
    """Err of each contact's xi_T against the rotation of its normal.

    Per contact present at gamma = 0 and at the end of the unprojected run.

    Parameters
    ----------
    spec : QuickSpec
        The Chapter-4 run parameters (N, seed).
    noproj : AQSResult
        The unprojected run of :func:`err_runs`.

    Returns
    -------
    dict
        ``err``: Err of xi_T per contact (Eq. F.1); ``rot``: |sin| of the rotation of its normal
        since gamma = 0; ``contacts``, ``gamma_end``, the medians ``median_err`` and
        ``median_rot``, and ``corr``, the correlation of their logarithms.
    """
    p_end = noproj.packing
    p0 = runs.start_packing("harmonic_noproj", spec.n, spec.seed)
    m0 = runs.model_for("harmonic_noproj")
    ge, g0 = contact_geometry(p_end, m0), contact_geometry(p0, m0)
    ke, k0 = ge.i * p_end.n + ge.j, g0.i * p0.n + g0.j
    _, ie, i0 = np.intersect1d(ke, k0, return_indices=True)
    xi = ge.xi[ie]
    nrm = np.hypot(xi[:, 0], xi[:, 1])
    ok = nrm > 0
    err_c = np.abs(xi[ok, 0] * ge.n[:, 0][ie][ok] + xi[ok, 1] * ge.n[:, 1][ie][ok]) / nrm[ok]
    rot = np.abs(ge.n[:, 0][ie][ok] * g0.n[:, 1][i0][ok] - ge.n[:, 1][ie][ok] * g0.n[:, 0][i0][ok])
    return dict(err=err_c, rot=rot, contacts=int(ok.sum()), gamma_end=float(p_end.gamma),
                median_err=float(np.median(err_c)), median_rot=float(np.median(rot)),
                corr=float(np.corrcoef(np.log(err_c + 1e-30), np.log(rot + 1e-30))[0, 1]))


def final_err(run) -> float:
    """Err of Eq. (F.1) on the final state of a Chapter-4 (projected) run.

    Parameters
    ----------
    run : AQSResult
        A Chapter-4 run (harmonic model with the projection).

    Returns
    -------
    float
        Err [dimensionless].
    """
    return float(err_f1(run.packing, runs.model_for("harmonic")))


# ---------------------------------------------------------------------------------------------
# App. G: the smallest eigenvalue near stress-drop points

def event_refinement(scale: str = "quick") -> dict:
    """App. G's data: the largest stress drop of the Chapter-4 run, refined.

    Refined by the AQS driver to each Delta gamma_Th < 1e-4 of ``spec.th_list`` and by
    :func:`thesis_repro.studies.appG_precursor.precursor_study` to 1e-10, with the frictionless
    Hertz control.  Every run is a record of the store.

    Parameters
    ----------
    scale : str
        ``"quick"`` or ``"paper"``.

    Returns
    -------
    dict
        ``spec``, ``g0`` (gamma_c- of the coarse event) [dimensionless], ``branches``
        ``{th: (records, events)}`` (1e-4: the coarse run and its event), ``harmonic`` and
        ``hertz0`` (the stored precursor studies).
    """
    from thesis_repro.studies import appG_precursor as pc
    spec = runs.quick_spec(scale)
    specs = pc.study_specs(scale)
    coarse = runs.coarse_run("harmonic", spec.n, spec.seed, spec.gamma_max)
    # the largest drop in App. G's strain window (appG_precursor.EVENT_WINDOW, both scales)
    near = [e for e in coarse.events if runs.Event.of(e).gamma_minus <= pc.EVENT_WINDOW]
    ev0 = near[int(np.argmax([runs.Event.of(e).drop for e in near]))]
    g0 = runs.Event.of(ev0).gamma_minus
    branches = {1e-4: (coarse.records, [ev0])}
    for th in [t for t in spec.th_list if t < 1e-4]:
        rec, evs, _ = runs.branch_run("harmonic", spec.n, spec.seed, g0 + 2e-4, th, coarse)
        branches[th] = (rec, evs)
    return dict(spec=spec, g0=g0, branches=branches,
                harmonic=pc.precursor_study(specs["harmonic"]),
                hertz0=pc.precursor_study(specs["hertz0"]))


def gamma_c_convergence(G: dict):
    """Fig. G.2: gamma_c against the threshold Delta gamma_Th.

    Parameters
    ----------
    G : dict
        :func:`event_refinement`.

    Returns
    -------
    ths : ndarray
        Delta gamma_Th, sorted [dimensionless].
    gamma_c : ndarray
        gamma_c+ of the first event of each branch and of the 1e-10 refinement [dimensionless].
    """
    b = G["branches"]
    ths = np.array(sorted(b) + [1e-10])
    gcs = np.array([runs.Event.of(b[t][1][0]).gamma_plus for t in sorted(b)]
                   + [float(G["harmonic"]["gamma_plus"])])
    o = np.argsort(ths)
    return ths[o], gcs[o]


def precursor_fits(d: dict) -> tuple[dict, dict]:
    """The fits of lambda_min against s = gamma_c - gamma (App. G).

    lambda = A s^beta on 1e-9 <= s <= 1e-7 and with the saddle-node correction
    A s^beta (1 + B s^{1/2}) on 1e-9 <= s <= 1e-6 (windows widened by 1 % so the end points are
    in).

    Parameters
    ----------
    d : dict
        A precursor study with arrays ``s`` [dimensionless] and ``app_lambda_min``.

    Returns
    -------
    power : dict
        :func:`thesis_repro.studies.appG_precursor.fit_power`.
    corrected : dict
        :func:`thesis_repro.studies.appG_precursor.fit_power_corrected`.
    """
    from thesis_repro.studies import appG_precursor as pc
    w1 = (d["s"] >= 0.99e-9) & (d["s"] <= 1.01e-7)
    w2 = (d["s"] >= 0.99e-9) & (d["s"] <= 1.01e-6)
    return (pc.fit_power(d["s"][w1], d["app_lambda_min"][w1]),
            pc.fit_power_corrected(d["s"][w2], d["app_lambda_min"][w2]))


# ---------------------------------------------------------------------------------------------
# App. I: the harmonic Jacobian against the Hessian

def jacobian_minus_hessian(p, m) -> dict:
    """max |J - H| [k_N] of a harmonic state split into blocks.

    J is the exact kernel Jacobian, H the Hessian of Eq. (4.20).

    Parameters
    ----------
    p : Packing
        The state.
    m : ContactModel
        The harmonic contact model.

    Returns
    -------
    dict
        ``total``, ``tt`` (x, y rows and columns), ``lt`` (torque rows), ``tl`` (l columns),
        ``ll`` [k_N]; ``pred``: the history term App. I.2 drops as predicted per contact, max
        k_T |P xi_T| / r with the projection, k_T |xi_T . n| / r without; and the asymmetry
        ``sym_J`` = max |J - J^T|.
    """
    J = jacobian(p, m).toarray()
    D = J - hessian(p, m).toarray()
    n = p.n
    t = np.r_[[a for i in range(n) for a in (3 * i, 3 * i + 1)]]
    l = np.arange(2, 3 * n, 3)
    g = contact_geometry(p)
    xi = g.xi
    xin = xi[:, 0] * g.n[:, 0] + xi[:, 1] * g.n[:, 1]
    if m.projection:
        pred = m.kt * np.hypot(xi[:, 0] - xin * g.n[:, 0], xi[:, 1] - xin * g.n[:, 1]) / g.r
    else:
        pred = m.kt * np.abs(xin) / g.r
    return dict(total=np.abs(D).max(), tt=np.abs(D[np.ix_(t, t)]).max(),
                lt=np.abs(D[np.ix_(l, t)]).max(), tl=np.abs(D[np.ix_(t, l)]).max(),
                ll=np.abs(D[np.ix_(l, l)]).max(), pred=pred.max() if pred.size else 0.0,
                sym_J=np.abs(J - J.T).max())


def jacobian_hessian_study(scale: str = "quick") -> dict:
    """App. I's states.

    Parameters
    ----------
    scale : str
        ``"quick"`` or ``"paper"``.

    Returns
    -------
    dict
        ``spec``; the Chapter-4 run (``run``, projection) and the unprojected run (``run0``); the
        start state with xi_T = 0 (``start``) and its check (``start_check``:
        :func:`jacobian_minus_hessian`, and ``fd`` = max |J_fd - H| [k_N] with FD step 1e-5 [d]);
        and the ``states`` [(label, Packing, model)] examined: both final states and gamma_c- of
        every event.
    """
    from thesis_repro.protocols.aqs import unpack_state
    spec = runs.quick_spec(scale)
    model = runs.model_for("harmonic")
    m0 = runs.model_for("harmonic_noproj")
    run = runs.coarse_run("harmonic", spec.n, spec.seed, spec.gamma_max)
    run0 = runs.run_without_states("harmonic_noproj", spec.n, spec.seed, spec.err_gamma_max)
    start = runs.start_packing("harmonic", spec.n, spec.seed)
    fd = np.abs(jacobian_fd(start, model, 1e-5) - hessian(start, model).toarray()).max()
    states = [("final, projection", run.packing, model), ("final, no projection", run0.packing, m0)]
    states += [(f"event {k} gamma_c-", unpack_state(ev, "minus_"), model)
               for k, ev in enumerate(run.events)]
    return dict(spec=spec, run=run, run0=run0, start=start, states=states,
                start_check={**jacobian_minus_hessian(start, model), "fd": fd})
