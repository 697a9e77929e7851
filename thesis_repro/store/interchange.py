"""Packings in and out of LAMMPS data and dump files and HOOMD's GSD files (which OVITO reads).

Conventions shared by the three formats
---------------------------------------
* **Box and strain.**  The package's box is a square of side L with Lees–Edwards images: the
  image displaced by +L in y is displaced by the offset gamma L in x (Sec. 3.2, App. H.2).  This is
  a triclinic cell with lattice vectors a = (L, 0) and b = (gamma L, L):

  - LAMMPS: ``xlo xhi = 0 L``, ``ylo yhi = 0 L``, tilt ``xy = gamma L`` (the same convention as
    ``fix deform xy``; checked against LAMMPS by tests/peer/test_lammps_agreement.py), so
    ``gamma = xy / L``;
  - GSD/HOOMD: ``box = [L, L, 0, xy, 0, 0]`` with the tilt *factor* ``xy = gamma`` (HOOMD's
    second lattice vector is (xy Ly, Ly)); HOOMD's cell is centred on the origin.

  A non-square box, a tilt in xz or yz, or a third dimension cannot be represented
  (:class:`InterchangeError`).
* **Coordinates.**  The package keeps unwrapped coordinates q = (x, y, l) with the angular
  coordinate l_i = d_i theta_i / 2 (an arc length [length]).  Writers fold the positions into the
  cell (``wrap=True``, the usual LAMMPS/OVITO picture) and write image flags; readers return the
  positions as written and apply the image flags only with ``unwrap=True``.  The minimum-image
  forces do not depend on the fold except through round-off of the coordinates (a fold moves a
  coordinate by a lattice vector, i.e. changes it by <= 1 ulp of L).
* **Units.**  Files carry numbers in their own units; readers do not rescale (see
  :func:`thesis_repro.app.analyze.to_internal_units` for the package's units d = m = k_N = 1).

What each format holds
----------------------
==================  ================================  =============================  ==========
quantity            LAMMPS data (atom_style sphere)   LAMMPS custom dump             GSD
==================  ================================  =============================  ==========
positions           exact (17 digits)                 exact (17 digits)              float32 +
                                                                                     exact log
diameters           exact                             exact (``diameter``/``radius``)  idem
masses              via density (1 ulp, see below)    exact if a ``mass`` column      idem
angular coordinate  not held: read as l = 0            column ``l`` (or ``theta``)    idem
velocities          ``Velocities`` section             ``vx vy omegaz`` if present    idem
tangential history  not held: read as xi_T = 0         not held: xi_T = 0             log chunk
==================  ================================  =============================  ==========

LAMMPS data files and dumps have no place for the per-contact tangential history xi_T
(Eq. 3.9).  Reading one assumes xi_T = 0 for every contact, i.e. the state right after friction is
switched on (Sec. 2.3.2): a frictionless force-balanced packing is then also force-balanced with
friction, whereas a packing relaxed *with* friction elsewhere loses its tangential forces and
must be relaxed again (``thesis-repro analyze --relax``).  GSD files written here carry the
whole state in float64 log chunks ``log/thesis_repro/packing/*`` (positions, velocities,
diameters, masses, inertias, box, strain, neighbor pairs and xi_T), next to HOOMD's float32
particle fields that OVITO and HOOMD read; a GSD file written by other code is read from the
float32 fields (7 significant digits: overlaps of ~1e-3 d are then resolved only to ~1e-4 of
themselves, so such a packing must be relaxed before its Jacobian means anything).

Masses in LAMMPS data files: ``atom_style sphere`` stores a density, and LAMMPS's read_data sets
m = density * (4/3) pi r^3 *also in 2D* (LAMMPS 2025.7.22, checked by tests/peer).  The writer
stores density = m / ((4/3) pi r^3) with 17 digits, so a mass comes back to within 1 ulp.  The
moment of inertia is not stored by either LAMMPS format: the readers set the disc value
I = m d^2 / 8 (what ``fix nve/sphere disc`` uses, and the package's convention, Sec. 3.2).
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from thesis_repro.kernel.neighbors import Contacts
from thesis_repro.kernel.packing import Packing

__all__ = ["InterchangeError", "Imported", "load", "read_packing", "save", "fold_into_cell",
           "write_lammps_data", "read_lammps_data", "write_lammps_dump", "read_lammps_dump",
           "write_gsd", "read_gsd", "FORMATS"]

FORMATS = ("lammps-data", "lammps-dump", "gsd")

#: key prefix of the exact state in a GSD frame's log
GSD_PREFIX = "thesis_repro/packing/"

_SPHERE_VOLUME = 4.0 * math.pi / 3.0


class InterchangeError(ValueError):
    """A file that cannot be read as a 2D disk packing; the message is one line naming the file
    and what is wrong."""


@dataclass
class Imported:
    """A packing read from a file.

    Attributes
    ----------
    packing : Packing
        The state, in the file's units.
    format : str
        One of :data:`FORMATS`.
    path : str
        The file.
    frame : int or None
        Frame index (dump, GSD) or None.
    step : int or None
        LAMMPS timestep / GSD step, if any.
    history : bool
        Whether the tangential history xi_T came from the file (else xi_T = 0).
    assumptions : list of str
        One sentence per quantity that the file did not hold and was assumed.
    """

    packing: Packing
    format: str
    path: str
    frame: int | None = None
    step: int | None = None
    history: bool = False
    assumptions: list = field(default_factory=list)


# ----------------------------------------------------------------------------------------------
# geometry helpers
# ----------------------------------------------------------------------------------------------
def fold_into_cell(q, L, offset):
    """Positions folded into the triclinic cell 0 <= y < L, offset y / L <= x < L + offset y / L.

    Parameters
    ----------
    q : (N, 2) or (N, 3) array
        Unwrapped positions [length unit of the file, d for the package] (extra columns
        ignored).
    L : float
        Box side [same length unit].
    offset : float
        Lees–Edwards offset gamma L = LAMMPS tilt xy [same length unit].

    Returns
    -------
    x : (N, 2) array
        Folded positions; a point already in the cell is returned unchanged (bit for bit).
    image : (N, 2) int64 array
        Image flags (ix, iy) with q = x + ix (L, 0) + iy (offset, L) up to round-off.
    """
    q = np.asarray(q, dtype=np.float64)
    x = q[:, 0].copy()
    y = q[:, 1].copy()
    iy = np.floor(y / L)
    y = np.where(iy != 0, y - iy * L, y)
    x = np.where(iy != 0, x - iy * offset, x)
    hi = y >= L                      # round-off of the subtraction can leave exactly L
    y[hi] -= L
    x[hi] -= offset
    iy[hi] += 1
    ix = np.floor((x - offset * y / L) / L)
    x = np.where(ix != 0, x - ix * L, x)
    return np.stack([x, y], axis=1), np.stack([ix, iy], axis=1).astype(np.int64)


def _unwrap(x, image, L, offset):
    out = x.copy()
    ix, iy = image[:, 0], image[:, 1]
    out[:, 0] = np.where((ix != 0) | (iy != 0), x[:, 0] + ix * L + iy * offset, x[:, 0])
    out[:, 1] = np.where(iy != 0, x[:, 1] + iy * L, x[:, 1])
    return out


def _types(diam):
    """LAMMPS/HOOMD types 1, 2, ... by distinct diameter (largest first)."""
    uniq = np.unique(diam)[::-1]
    t = np.searchsorted(-uniq, -diam) + 1
    return uniq, t.astype(np.int64)


def _square(path, lx, ly):
    if not (math.isfinite(lx) and math.isfinite(ly) and lx > 0 and ly > 0):
        raise InterchangeError(f"{path}: box lengths must be finite and > 0, got Lx = {lx}, "
                               f"Ly = {ly}")
    if abs(lx - ly) > 8 * np.finfo(float).eps * max(lx, ly):
        raise InterchangeError(f"{path}: the box is not square (Lx = {lx!r}, Ly = {ly!r}); the "
                               "package's Lees–Edwards box is a square of side L")
    return ly


def _packing(path, xy, diam, mass, L, gamma, v=None, inertia=None):
    n = xy.shape[0]
    if n < 2:
        raise InterchangeError(f"{path}: needs at least 2 grains, found {n}")
    for name, a in (("diameter", diam), ("mass", mass)):
        if not np.all(np.isfinite(a)) or np.any(a <= 0):
            raise InterchangeError(f"{path}: every {name} must be finite and > 0 (found "
                                   f"{int(np.sum(~(np.isfinite(a) & (a > 0))))} that are not)")
    if not np.all(np.isfinite(xy)):
        raise InterchangeError(f"{path}: non-finite coordinates")
    if L <= 2.0 * float(diam.max()):
        raise InterchangeError(f"{path}: box side L = {L:.6g} must exceed twice the largest "
                               f"diameter ({2 * diam.max():.6g}) for the minimum-image convention")
    q = np.zeros((n, 3))
    q[:, :xy.shape[1]] = xy
    vv = np.zeros((n, 3)) if v is None else v
    inert = mass * diam**2 / 8.0 if inertia is None else inertia
    return Packing(q, vv, diam, mass, inert, L, gamma, Contacts())


def _atomic_text(path, text):
    from thesis_repro.kernel.atomic import write_text
    write_text(path, text)


def _r(x):
    """Shortest decimal that reads back as the same float64."""
    return repr(float(x))


def _check_packing(packing):
    if not isinstance(packing, Packing):
        raise ValueError(f"packing must be a thesis_repro.Packing, got {type(packing).__name__}")


# ----------------------------------------------------------------------------------------------
# LAMMPS data files
# ----------------------------------------------------------------------------------------------
_HEADER_GAMMA = re.compile(r"thesis_repro .*gamma = (\S+)")


def write_lammps_data(packing: Packing, path, *, wrap: bool = True) -> Path:
    """Write a LAMMPS data file (``atom_style sphere``, 2D) that ``read_data`` accepts.

    Box ``0 L`` in x and y, ``-0.5 0.5`` in z (LAMMPS 2D needs a z extent around 0), tilt
    ``xy = gamma L`` when the packing is sheared (a triclinic box; for |gamma| > 1/2 LAMMPS needs
    ``box tilt large`` or a ``change_box`` to reduce the tilt, which does not change the
    Lees–Edwards lattice).  Atoms ``id type diameter density x y z ix iy iz`` with one type per
    distinct diameter and density = m / ((4/3) pi r^3) (LAMMPS's read_data convention, also in
    2D); ``Velocities`` ``id vx vy vz wx wy wz`` with omega_z = 2 qdot_l / d.  The header line
    records gamma exactly so that :func:`read_lammps_data` restores it bit for bit.

    Not written (the format has no place for them): the angular coordinate l and the tangential
    history xi_T (see the module docstring).

    Parameters
    ----------
    packing : Packing
        State to write.
    path : str or Path
        Output file.
    wrap : bool
        Fold positions into the cell with image flags (default) or write q as it is (image flags
        0; LAMMPS folds on reading).

    Returns
    -------
    Path of the file (written atomically).
    """
    _check_packing(packing)
    from thesis_repro import __version__
    p = packing
    L, off = p.L, p.offset
    if wrap:
        x, img = fold_into_cell(p.q, L, off)
    else:
        x, img = p.q[:, :2].copy(), np.zeros((p.n, 2), np.int64)
    uniq, types = _types(p.diam)
    rad = 0.5 * p.diam
    dens = p.mass / (_SPHERE_VOLUME * rad**3)
    lines = [f"LAMMPS data file written by thesis_repro {__version__}: 2D disks, "
             f"gamma = {_r(p.gamma)} (Lees-Edwards strain, xy = gamma L)", "",
             f"{p.n} atoms", f"{len(uniq)} atom types", "",
             f"0 {_r(L)} xlo xhi", f"0 {_r(L)} ylo yhi", "-0.5 0.5 zlo zhi"]
    if off != 0.0:
        lines.append(f"{_r(off)} 0 0 xy xz yz")
    lines += ["", "Atoms # sphere", ""]
    for k in range(p.n):
        lines.append(f"{k + 1} {types[k]} {_r(p.diam[k])} {_r(dens[k])} {_r(x[k, 0])} "
                     f"{_r(x[k, 1])} 0 {img[k, 0]} {img[k, 1]} 0")
    lines += ["", "Velocities", ""]
    om = 2.0 * p.v[:, 2] / p.diam
    for k in range(p.n):
        lines.append(f"{k + 1} {_r(p.v[k, 0])} {_r(p.v[k, 1])} 0 0 0 {_r(om[k])}")
    _atomic_text(path, "\n".join(lines) + "\n")
    return Path(path)


_SECTIONS = {"Atoms", "Velocities", "Masses", "Ellipsoids", "Lines", "Triangles", "Bodies",
             "Bonds", "Angles", "Dihedrals", "Impropers", "Pair Coeffs", "PairIJ Coeffs",
             "Bond Coeffs", "Angle Coeffs", "Dihedral Coeffs", "Improper Coeffs",
             "BondBond Coeffs", "BondAngle Coeffs", "MiddleBondTorsion Coeffs",
             "EndBondTorsion Coeffs", "AngleTorsion Coeffs", "AngleAngleTorsion Coeffs",
             "BondBond13 Coeffs", "AngleAngle Coeffs"}


def read_lammps_data(path, *, unwrap: bool = False) -> Imported:
    """Read a LAMMPS data file of ``atom_style sphere`` in 2D (e.g. from ``write_data``).

    Columns of ``Atoms # sphere``: ``id type diameter density x y z [ix iy iz]`` (LAMMPS's
    write_data names the style in that comment; a section without the comment is read with
    these columns); masses are
    m = density (4/3) pi r^3 as LAMMPS's read_data sets them (also in 2D), I = m d^2 / 8; the
    ``Velocities`` section, if present, gives (vx, vy) and qdot_l = d omega_z / 2.  Atoms are
    ordered by id.  The file holds no angular coordinate (l = 0) and no tangential history
    (xi_T = 0: the state right after friction is switched on, Sec. 2.3.2).

    Parameters
    ----------
    path : str or Path
        LAMMPS data file.
    unwrap : bool
        Add the image flags to the positions (default: positions as written).

    Returns
    -------
    Imported
        The packing (in the file's units) with what was assumed.

    Raises
    ------
    InterchangeError
        Unreadable file, another atom style, a 3D system (z spread or a z velocity / x, y
        angular velocity), a non-square box, xz or yz tilt.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise InterchangeError(f"{path}: cannot read ({type(exc).__name__}: {exc})") from None
    lines = text.splitlines()
    if not lines:
        raise InterchangeError(f"{path}: empty file")
    head = {}
    sections = {}
    cur = None
    style = None
    for raw in lines[1:]:
        line = raw.split("#", 1)[0].strip()
        name = raw.strip()
        base = name.split("#", 1)[0].strip()
        if base in _SECTIONS:
            cur = base
            sections[cur] = []
            if base == "Atoms" and "#" in name:
                style = name.split("#", 1)[1].strip()
            continue
        if not line:
            continue
        if cur is None:
            toks = line.split()
            kw = " ".join(t for t in toks if not _isnum(t))
            vals = [t for t in toks if _isnum(t)]
            head[kw] = vals
        else:
            sections[cur].append(line.split())
    try:
        n = int(head["atoms"][0])
        xlo, xhi = map(float, head["xlo xhi"])
        ylo, yhi = map(float, head["ylo yhi"])
    except (KeyError, ValueError, IndexError):
        raise InterchangeError(f"{path}: not a LAMMPS data file (no 'atoms', 'xlo xhi' or "
                               "'ylo yhi' header line)") from None
    xy, xz, yz = (map(float, head["xy xz yz"]) if "xy xz yz" in head else (0.0, 0.0, 0.0))
    if xz != 0.0 or yz != 0.0:
        raise InterchangeError(f"{path}: tilt xz = {xz}, yz = {yz} describes a 3D cell; only "
                               "the xy tilt (Lees–Edwards shear along x) is supported")
    if style is not None and style.split()[0] != "sphere":
        raise InterchangeError(f"{path}: atom style '{style}' is not supported; needs "
                               "'atom_style sphere' (per-atom diameter and density)")
    rows = sections.get("Atoms")
    if not rows or len(rows) != n:
        raise InterchangeError(f"{path}: the Atoms section has {len(rows or [])} lines, the "
                               f"header says {n} atoms")
    ncol = {len(r) for r in rows}
    if ncol - {7, 10}:
        raise InterchangeError(f"{path}: Atoms lines have {sorted(ncol)} columns; atom_style "
                               "sphere has 7 (id type diameter density x y z) or 10 (+ ix iy "
                               "iz)")
    try:
        a = np.array([[float(t) for t in r[:7]] for r in rows])
        img = np.array([[int(t) for t in r[7:9]] if len(r) == 10 else [0, 0] for r in rows],
                       dtype=np.int64)
    except ValueError as exc:
        raise InterchangeError(f"{path}: unreadable Atoms line ({exc})") from None
    order = np.argsort(a[:, 0], kind="stable")
    a, img = a[order], img[order]
    ids = a[:, 0].astype(np.int64)
    z = a[:, 6]
    if np.ptp(z) != 0.0:
        raise InterchangeError(f"{path}: atoms at different z (spread {np.ptp(z):.3g}): a 3D "
                               "system; the package analyses 2D disk packings")
    L = _square(path, xhi - xlo, yhi - ylo)
    diam = a[:, 2]
    rad = 0.5 * diam
    mass = a[:, 3] * (_SPHERE_VOLUME * rad**3)
    pos = np.column_stack([a[:, 4] - xlo if xlo else a[:, 4], a[:, 5] - ylo if ylo else a[:, 5]])
    if unwrap:
        pos = _unwrap(pos, img, L, xy)
    gamma = xy / L
    m = _HEADER_GAMMA.search(lines[0])
    if m:
        try:
            g = float(m.group(1))
            if g * L == xy:
                gamma = g
        except ValueError:
            pass
    v = None
    vel = sections.get("Velocities")
    assumptions = ["angular coordinate l = 0 (a LAMMPS data file holds no rotation angle)",
                   "tangential history xi_T = 0 for every contact (a LAMMPS data file holds "
                   "none): the state right after friction is switched on",
                   "masses m = density (4/3) pi r^3 (LAMMPS read_data), I = m d^2 / 8 (disc)"]
    if vel:
        try:
            vv = {int(r[0]): [float(t) for t in r[1:7]] for r in vel}
            va = np.array([vv[i] for i in ids])
        except (ValueError, KeyError, IndexError):
            raise InterchangeError(f"{path}: unreadable Velocities section (needs id vx vy vz "
                                   "wx wy wz for every atom)") from None
        if np.any(va[:, 2] != 0) or np.any(va[:, 3:5] != 0):
            raise InterchangeError(f"{path}: nonzero vz or omega_x, omega_y: a 3D motion")
        v = np.column_stack([va[:, 0], va[:, 1], 0.5 * diam * va[:, 5]])
    p = _packing(path, pos, diam, mass, L, gamma, v)
    return Imported(p, "lammps-data", str(path), None, None, False, assumptions)


def _isnum(t):
    try:
        float(t)
        return True
    except ValueError:
        return False


# ----------------------------------------------------------------------------------------------
# LAMMPS dump files
# ----------------------------------------------------------------------------------------------
def write_lammps_dump(packing: Packing, path, *, step: int = 0, append: bool = False,
                      wrap: bool = True) -> Path:
    """Write one frame of a LAMMPS custom dump: ``id type x y z ix iy diameter mass vx vy
    omegaz l`` (17 significant digits, box ``BOUNDS xy xz yz pp pp pp`` when sheared).

    ``l`` is the package's angular coordinate d theta / 2 [length] (a column name of our choice;
    LAMMPS itself has no rotation angle for spheres).  The tangential history is not written
    (the format has no per-contact data).  ``append`` adds a frame to an existing file
    (not atomic); otherwise the file is written atomically.

    Parameters
    ----------
    packing : Packing
        State to write.
    path : str or Path
        Output file.
    step : int
        LAMMPS timestep written in the header.
    append : bool
        Add a frame to an existing file.
    wrap : bool
        Fold positions into the cell with image flags (default) or write q as it is.

    Returns
    -------
    Path
        The file written.
    """
    _check_packing(packing)
    p = packing
    L, off = p.L, p.offset
    if wrap:
        x, img = fold_into_cell(p.q, L, off)
    else:
        x, img = p.q[:, :2].copy(), np.zeros((p.n, 2), np.int64)
    _, types = _types(p.diam)
    out = ["ITEM: TIMESTEP", str(int(step)), "ITEM: NUMBER OF ATOMS", str(p.n)]
    if off != 0.0:
        out += ["ITEM: BOX BOUNDS xy xz yz pp pp pp",
                f"{_r(min(0.0, off))} {_r(L + max(0.0, off))} {_r(off)}",
                f"0 {_r(L)} 0", "-0.5 0.5 0"]
    else:
        out += ["ITEM: BOX BOUNDS pp pp pp", f"0 {_r(L)}", f"0 {_r(L)}", "-0.5 0.5"]
    out.append("ITEM: ATOMS id type x y z ix iy diameter mass vx vy omegaz l")
    om = 2.0 * p.v[:, 2] / p.diam
    for k in range(p.n):
        out.append(f"{k + 1} {types[k]} {_r(x[k, 0])} {_r(x[k, 1])} 0 {img[k, 0]} {img[k, 1]} "
                   f"{_r(p.diam[k])} {_r(p.mass[k])} {_r(p.v[k, 0])} {_r(p.v[k, 1])} "
                   f"{_r(om[k])} {_r(p.q[k, 2])}")
    text = "\n".join(out) + "\n"
    if append:
        with open(path, "a") as fh:
            fh.write(text)
    else:
        _atomic_text(path, text)
    return Path(path)


def read_lammps_dump(path, *, frame: int = -1, unwrap: bool = False) -> Imported:
    """Read one frame of a LAMMPS custom dump of a 2D packing.

    Needed columns: ``id``, positions (``x y``, ``xu yu`` unwrapped, or ``xs ys`` scaled) and
    ``diameter`` or ``radius``.  Optional: ``mass`` (else m proportional to d^2 with the
    largest grain's mass 1, the package's convention — recorded as an assumption), ``ix iy``,
    ``vx vy``, ``omegaz``, and the angular coordinate ``l`` [length] or ``theta`` [rad] (else
    l = 0).  A ``z`` column with a spread, ``vz`` or ``omegax/omegay`` nonzero, or a
    non-periodic x or y boundary is rejected.  The tangential history is not held (xi_T = 0).

    Parameters
    ----------
    path : str or Path
        LAMMPS dump file.
    frame : int
        Index of the frame (Python convention; -1 = last).
    unwrap : bool
        Add image flags (``ix iy``) to ``x y`` positions.

    Returns
    -------
    Imported
        The packing (in the file's units) with what was assumed.
    """
    path = Path(path)
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise InterchangeError(f"{path}: cannot read ({type(exc).__name__}: {exc})") from None
    starts = [i for i, s in enumerate(lines) if s.startswith("ITEM: TIMESTEP")]
    if not starts:
        raise InterchangeError(f"{path}: not a LAMMPS dump (no 'ITEM: TIMESTEP')")
    try:
        f0 = starts[frame]
    except (IndexError, TypeError):
        raise InterchangeError(f"{path}: frame {frame!r} does not exist ({len(starts)} frames)"
                               ) from None
    fidx = starts.index(f0)
    try:
        step = int(lines[f0 + 1].split()[0])
        i = f0 + 2
        while not lines[i].startswith("ITEM: NUMBER OF ATOMS"):
            i += 1
        n = int(lines[i + 1].split()[0])
        i += 2
        while not lines[i].startswith("ITEM: BOX BOUNDS"):
            i += 1
        btoks = lines[i].split()[3:]
        tri = btoks[:3] == ["xy", "xz", "yz"]
        flags = btoks[3:] if tri else btoks
        b = [list(map(float, lines[i + 1 + k].split())) for k in range(3)]
        i += 4
        while not lines[i].startswith("ITEM: ATOMS"):
            i += 1
        cols = lines[i].split()[2:]
        rows = [lines[i + 1 + k].split() for k in range(n)]
    except (IndexError, ValueError):
        raise InterchangeError(f"{path}: frame {fidx} is truncated or malformed") from None
    if len(flags) >= 2 and (flags[0] != "pp" or flags[1] != "pp"):
        raise InterchangeError(f"{path}: boundaries {' '.join(flags)}: x and y must be periodic "
                               "(pp) for a Lees–Edwards box")
    if tri:
        xy, xz, yz = b[0][2], b[1][2], b[2][2]
        if xz != 0.0 or yz != 0.0:
            raise InterchangeError(f"{path}: tilt xz = {xz}, yz = {yz}: only xy is supported")
        xlo = b[0][0] - min(0.0, xy)
        xhi = b[0][1] - max(0.0, xy)
    else:
        xy = 0.0
        xlo, xhi = b[0][0], b[0][1]
    ylo, yhi = b[1][0], b[1][1]
    ly = yhi - ylo
    L = _square(path, xhi - xlo, ly)
    col = {c: k for k, c in enumerate(cols)}
    if "id" not in col:
        raise InterchangeError(f"{path}: the dump has no 'id' column")
    if any(len(r) != len(cols) for r in rows):
        raise InterchangeError(f"{path}: frame {fidx} has lines with a wrong number of columns")
    try:
        data = np.array([[float(t) for t in r] for r in rows]).reshape(n, len(cols))
    except ValueError as exc:
        raise InterchangeError(f"{path}: unreadable number in frame {fidx} ({exc})") from None
    data = data[np.argsort(data[:, col["id"]], kind="stable")]

    def c(name):
        return data[:, col[name]]

    if "z" in col and np.ptp(c("z")) != 0.0:
        raise InterchangeError(f"{path}: atoms at different z: a 3D system; the package "
                               "analyses 2D disk packings")
    for name in ("vz", "omegax", "omegay"):
        if name in col and np.any(c(name) != 0.0):
            raise InterchangeError(f"{path}: nonzero {name}: a 3D motion")
    if "x" in col and "y" in col:
        pos = np.column_stack([c("x") - xlo if xlo else c("x"), c("y") - ylo if ylo else c("y")])
        if unwrap and "ix" in col and "iy" in col:
            pos = _unwrap(pos, np.column_stack([c("ix"), c("iy")]).astype(np.int64), L, xy)
    elif "xu" in col and "yu" in col:
        pos = np.column_stack([c("xu") - xlo, c("yu") - ylo])
    elif "xs" in col and "ys" in col:
        pos = np.column_stack([c("xs") * L + c("ys") * xy, c("ys") * L])
    else:
        raise InterchangeError(f"{path}: no position columns (x y, xu yu or xs ys)")
    if "diameter" in col:
        diam = c("diameter").copy()
    elif "radius" in col:
        diam = 2.0 * c("radius")
    else:
        raise InterchangeError(f"{path}: no 'diameter' or 'radius' column: grain sizes unknown")
    assumptions = ["tangential history xi_T = 0 for every contact (a dump holds none): the "
                   "state right after friction is switched on",
                   "I = m d^2 / 8 (disc; a dump holds no moment of inertia)"]
    if "mass" in col:
        mass = c("mass").copy()
    else:
        mass = (diam / diam.max()) ** 2
        assumptions.append("masses m_i = (d_i / d_max)^2 (no 'mass' column; the package's "
                           "convention, Sec. 3.2)")
    v = np.zeros((n, 3))
    if "vx" in col and "vy" in col:
        v[:, 0], v[:, 1] = c("vx"), c("vy")
    if "omegaz" in col:
        v[:, 2] = 0.5 * diam * c("omegaz")
    xyl = np.zeros((n, 3))
    xyl[:, :2] = pos
    if "l" in col:
        xyl[:, 2] = c("l")
    elif "theta" in col:
        xyl[:, 2] = 0.5 * diam * c("theta")
    else:
        assumptions.insert(0, "angular coordinate l = 0 (no 'l' or 'theta' column)")
    p = _packing(path, xyl, diam, mass, L, xy / L, v)
    return Imported(p, "lammps-dump", str(path), fidx, step, False, assumptions)


# ----------------------------------------------------------------------------------------------
# GSD
# ----------------------------------------------------------------------------------------------
def _gsd():
    try:
        import gsd.hoomd
    except ImportError as exc:  # pragma: no cover - gsd is a dependency
        raise InterchangeError(f"GSD support needs the 'gsd' package ({exc})") from None
    return gsd.hoomd


def write_gsd(packing: Packing, path, *, step: int = 0, append: bool = False) -> Path:
    """Write the packing as a GSD frame (HOOMD schema, 2D, which OVITO and HOOMD read) plus its
    exact float64 state in log chunks ``log/thesis_repro/packing/*`` (q, v, diam, mass, inertia,
    ``scal`` = [L, gamma, skin, ...] and the neighbor list with the tangential histories xi_T;
    the arrays of :func:`thesis_repro.kernel.packing.packing_arrays`; files written with the shorter
    layout, keys L, gamma, skin, are read too).

    HOOMD fields: box [L, L, 0, gamma, 0, 0]; positions folded into HOOMD's centred cell with
    image flags; diameter; mass; moment_inertia (0, 0, I); orientation quaternion
    (cos theta/2, 0, 0, sin theta/2) with theta = 2 l / d; velocity; typeid by diameter.  These
    are float32 (the schema's type).  ``append`` adds a frame to an existing file.

    Parameters
    ----------
    packing : Packing
        State to write.
    path : str or Path
        Output file.
    step : int
        GSD step of the frame.
    append : bool
        Add a frame to an existing file.

    Returns
    -------
    Path
        The file written.
    """
    _check_packing(packing)
    from thesis_repro.kernel.packing import packing_arrays
    hoomd = _gsd()
    p = packing
    L, off = p.L, p.offset
    x, img = fold_into_cell(p.q, L, off)
    f = hoomd.Frame()
    f.configuration.step = int(step)
    f.configuration.dimensions = 2
    f.configuration.box = [L, L, 0.0, p.gamma, 0.0, 0.0]
    uniq, types = _types(p.diam)
    f.particles.N = p.n
    f.particles.types = [f"d{u:.6g}" for u in uniq]
    f.particles.typeid = (types - 1).astype(np.uint32)
    pos = np.zeros((p.n, 3))
    pos[:, 0] = x[:, 0] - 0.5 * L - 0.5 * off
    pos[:, 1] = x[:, 1] - 0.5 * L
    f.particles.position = pos.astype(np.float32)
    im = np.zeros((p.n, 3), np.int32)
    im[:, :2] = img
    f.particles.image = im
    f.particles.diameter = p.diam.astype(np.float32)
    f.particles.mass = p.mass.astype(np.float32)
    mi = np.zeros((p.n, 3), np.float32)
    mi[:, 2] = p.inertia
    f.particles.moment_inertia = mi
    th = p.theta
    ori = np.zeros((p.n, 4), np.float32)
    ori[:, 0] = np.cos(0.5 * th)
    ori[:, 3] = np.sin(0.5 * th)
    f.particles.orientation = ori
    vel = np.zeros((p.n, 3), np.float32)
    vel[:, :2] = p.v[:, :2]
    f.particles.velocity = vel
    for k, a in packing_arrays(p).items():
        f.log[GSD_PREFIX + k] = np.atleast_1d(np.asarray(a))
    if append:
        with hoomd.open(str(path), "a") as fh:
            fh.append(f)
    else:
        from thesis_repro.kernel.atomic import replacing
        with replacing(path) as tmp:
            tmp.unlink()                      # gsd creates the file itself
            with hoomd.open(str(tmp), "w") as fh:
                fh.append(f)
    return Path(path)


def read_gsd(path, *, frame: int = -1, unwrap: bool = False) -> Imported:
    """Read one frame of a GSD file (HOOMD schema) as a 2D packing.

    A frame written by :func:`write_gsd` is restored exactly from its float64 log chunks,
    tangential history included (checked against the float32 fields; a mismatch — the file was
    changed by other code — falls back to the float32 fields with a note).  Otherwise positions,
    diameters, masses, moments of inertia (0 -> m d^2 / 8), orientations (theta = 2 atan2(q_z,
    q_w), l = d theta / 2) and velocities come from HOOMD's float32 fields (see the module
    docstring for what float32 means for a packing), xi_T = 0 and the angular velocities are 0.

    Parameters
    ----------
    path : str or Path
        GSD file.
    frame : int
        Index of the frame (Python convention; -1 = last).
    unwrap : bool
        Add the image flags to the positions.

    Returns
    -------
    Imported
        The packing (in the file's units) with what was assumed.

    Raises
    ------
    InterchangeError
        Not a GSD file, frame out of range, a 3D box or z spread, non-square box, xz/yz tilt.
    """
    from thesis_repro.kernel.packing import packing_from_arrays
    hoomd = _gsd()
    path = Path(path)
    try:
        fh = hoomd.open(str(path), "r")
    except Exception as exc:  # gsd raises RuntimeError/OSError for foreign files
        raise InterchangeError(f"{path}: not a readable GSD file ({type(exc).__name__}: {exc})"
                               ) from None
    with fh:
        nfr = len(fh)
        try:
            f = fh[frame]
        except (IndexError, TypeError):
            raise InterchangeError(f"{path}: frame {frame!r} does not exist ({nfr} frames)"
                                   ) from None
        fidx = frame % nfr if isinstance(frame, (int, np.integer)) else None
    box = np.asarray(f.configuration.box, dtype=np.float64)
    n = int(f.particles.N)
    if int(f.configuration.dimensions) != 2:
        raise InterchangeError(f"{path}: a {f.configuration.dimensions}D frame; the package "
                               "analyses 2D disk packings")
    if box[4] != 0.0 or box[5] != 0.0:
        raise InterchangeError(f"{path}: tilt xz = {box[4]}, yz = {box[5]}: only xy is "
                               "supported")
    pos = np.asarray(f.particles.position, dtype=np.float64).reshape(n, 3)
    if n and np.ptp(pos[:, 2]) != 0.0:
        raise InterchangeError(f"{path}: particles at different z: a 3D system")
    step = int(f.configuration.step)
    log = f.log or {}
    assumptions = []
    if GSD_PREFIX + "q" in log:
        arrays = {k[len(GSD_PREFIX):]: np.asarray(v) for k, v in log.items()
                  if k.startswith(GSD_PREFIX)}
        for k in ("L", "gamma", "skin"):          # scalars of the short layout, if written so
            if k in arrays:
                arrays[k] = float(np.ravel(arrays[k])[0])
        p = packing_from_arrays(arrays)
        x, _ = fold_into_cell(p.q, p.L, p.offset)
        ref = np.column_stack([pos[:, 0] + 0.5 * p.L + 0.5 * p.offset, pos[:, 1] + 0.5 * p.L])
        d = x - ref
        d[:, 1] -= p.L * np.round(d[:, 1] / p.L)
        d[:, 0] -= p.L * np.round(d[:, 0] / p.L)
        if p.n == n and np.max(np.abs(d)) <= 1e-5 * p.L:
            return Imported(p, "gsd", str(path), fidx, step, True, [])
        assumptions.append("the exact thesis_repro state in the log does not match the float32 "
                           "positions (file changed by other code): the float32 fields are used")
    L = _square(path, box[0], box[1])
    xy = box[3] * L
    q = np.zeros((n, 3))
    q[:, 0] = pos[:, 0] + 0.5 * L + 0.5 * xy
    q[:, 1] = pos[:, 1] + 0.5 * L
    if unwrap:
        img = np.asarray(f.particles.image, dtype=np.int64).reshape(n, 3)[:, :2]
        q[:, :2] = _unwrap(q[:, :2], img, L, xy)
    diam = np.asarray(f.particles.diameter, dtype=np.float64).ravel()
    mass = np.asarray(f.particles.mass, dtype=np.float64).ravel()
    mi = np.asarray(f.particles.moment_inertia, dtype=np.float64).reshape(n, 3)[:, 2]
    inertia = np.where(mi > 0, mi, mass * diam**2 / 8.0)
    if np.any(mi <= 0):
        assumptions.append("I = m d^2 / 8 (disc) where moment_inertia is 0")
    ori = np.asarray(f.particles.orientation, dtype=np.float64).reshape(n, 4)
    q[:, 2] = 0.5 * diam * 2.0 * np.arctan2(ori[:, 3], ori[:, 0])
    v = np.zeros((n, 3))
    v[:, :2] = np.asarray(f.particles.velocity, dtype=np.float64).reshape(n, 3)[:, :2]
    assumptions += ["positions, diameters and masses from HOOMD's float32 fields (7 digits)",
                    "tangential history xi_T = 0 for every contact (no thesis_repro log in the "
                    "frame): the state right after friction is switched on",
                    "angular velocities 0 (angmom not converted)"]
    p = _packing(path, q, diam, mass, L, box[3], v, inertia)
    return Imported(p, "gsd", str(path), fidx, step, False, assumptions)


# ----------------------------------------------------------------------------------------------
# dispatch
# ----------------------------------------------------------------------------------------------
_SUFFIX = {".data": "lammps-data", ".lmp": "lammps-data", ".dat": "lammps-data",
           ".dump": "lammps-dump", ".lammpstrj": "lammps-dump", ".gsd": "gsd"}


def detect_format(path) -> str:
    """Format of ``path`` from its suffix, else from its first bytes.

    Parameters
    ----------
    path : str or Path
        File to inspect.

    Returns
    -------
    str
        One of :data:`FORMATS`; a file that is neither GSD nor a dump is taken as a data file.

    Raises
    ------
    InterchangeError
        If the file cannot be read.
    """
    path = Path(path)
    fmt = _SUFFIX.get(path.suffix.lower())
    if fmt:
        return fmt
    try:
        with open(path, "rb") as fh:
            head = fh.read(256)
    except OSError as exc:
        raise InterchangeError(f"{path}: cannot read ({type(exc).__name__}: {exc})") from None
    if head[:8] == b"\xdf\x65" * 4:          # GSD magic number 0x65DF65DF65DF65DF
        return "gsd"
    if head.startswith(b"ITEM: TIMESTEP"):
        return "lammps-dump"
    return "lammps-data"


def load(path, *, format: str | None = None, frame: int = -1, unwrap: bool = False) -> Imported:
    """Read a packing from a LAMMPS data file, a LAMMPS dump or a GSD file.

    Parameters
    ----------
    path : str or Path
        File to read.
    format : {"lammps-data", "lammps-dump", "gsd"}, optional
        Default: from the suffix (.data/.lmp/.dat, .dump/.lammpstrj, .gsd) or the content.
    frame : int
        Frame of a dump or GSD file (-1 = last).
    unwrap : bool
        Apply image flags to the positions.

    Returns
    -------
    Imported
        The packing (in the file's units) with what was assumed.
    """
    path = Path(path)
    if not path.is_file():
        raise InterchangeError(f"{path}: no such file")
    fmt = detect_format(path) if format is None else format
    if fmt == "lammps-data":
        return read_lammps_data(path, unwrap=unwrap)
    if fmt == "lammps-dump":
        return read_lammps_dump(path, frame=frame, unwrap=unwrap)
    if fmt == "gsd":
        return read_gsd(path, frame=frame, unwrap=unwrap)
    raise ValueError(f"format must be one of {FORMATS} or None, got {format!r}")


def read_packing(path, **kw) -> Packing:
    """The :class:`Packing` of :func:`load` (same arguments).

    Parameters
    ----------
    path : str or Path
        File to read.
    **kw
        ``format``, ``frame``, ``unwrap`` of :func:`load`.

    Returns
    -------
    Packing
    """
    return load(path, **kw).packing


def save(packing: Packing, path, *, format: str | None = None, **kw) -> Path:
    """Write ``packing`` in the format named by ``format`` or by the suffix of ``path``.

    Parameters
    ----------
    packing : Packing
        State to write.
    path : str or Path
        Output file.
    format : {"lammps-data", "lammps-dump", "gsd"}, optional
        Default: from the suffix of ``path``.
    **kw
        Passed to the writer (``wrap``, ``step``, ``append``).

    Returns
    -------
    Path
        The file written.
    """
    fmt = format or _SUFFIX.get(Path(path).suffix.lower())
    if fmt == "lammps-data":
        return write_lammps_data(packing, path, **kw)
    if fmt == "lammps-dump":
        return write_lammps_dump(packing, path, **kw)
    if fmt == "gsd":
        return write_gsd(packing, path, **kw)
    raise ValueError(f"format must be one of {FORMATS} (or a path ending in .data, .dump, "
                     f".gsd), got {format!r} for {path}")
