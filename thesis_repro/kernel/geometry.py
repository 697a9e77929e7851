"""Lees–Edwards periodic geometry of a square box of side L.

The box is periodic in x and y; an image of the box displaced by +L in y is displaced by the
image offset ``gamma * L`` in x (shear along x, Sec. 3.2 and App. H.2).  Coordinates are kept
*unwrapped*: the minimum image is taken for every pair, so the bookkeeping stays correct for any
accumulated strain (the offset enters only modulo L through the final x-wrap).
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def minimum_image(rx, ry, L, offset):
    """Minimum-image separation under Lees–Edwards boundaries.

    Parameters
    ----------
    rx, ry : float
        Raw separation r_i - r_j [d].
    L : float
        Box side [d].
    offset : float
        Image offset gamma L [d] (any value; only its value modulo L matters).

    Returns
    -------
    rx, ry : float
        Separation to the nearest image of j [d].
    k : float
        Number of boxes crossed in y (the image of j used is r_j + k (offset, L)); needed for
        the image's velocity when the strain changes in time.
    """
    k = np.floor(ry / L + 0.5)
    ry = ry - k * L
    rx = rx - k * offset
    rx = rx - L * np.floor(rx / L + 0.5)
    return rx, ry, k


@njit(cache=True)
def wrap_positions(q, L, offset):
    """Positions folded into [0, L)^2 through Lees–Edwards images (for cell binning only).

    Parameters
    ----------
    q : (N, 3) ndarray
        Unwrapped generalized coordinates (x, y, l) [d]; only x and y are read.
    L : float
        Box side [d].
    offset : float
        Lees–Edwards image offset gamma L [d].

    Returns
    -------
    (N, 2) ndarray
        Folded positions [d], each in [0, L).
    """
    n = q.shape[0]
    out = np.empty((n, 2))
    for i in range(n):
        ky = np.floor(q[i, 1] / L)
        y = q[i, 1] - ky * L
        x = q[i, 0] - ky * offset
        x = x - L * np.floor(x / L)
        # round-off can leave exactly L after the subtraction
        if y >= L:
            y -= L
            x -= offset
            x = x - L * np.floor(x / L)
        if x >= L:
            x -= L
        out[i, 0] = x
        out[i, 1] = y
    return out


def pair_separation(q, i, j, L, gamma):
    """Vectorised minimum-image separations r_i - r_j [d] for index arrays ``i``, ``j``.

    The minimum image under the Lees–Edwards boundary conditions of Secs. 3.2 and 4.2, with
    the image and the arithmetic of the force kernel (:func:`lees_edwards_separation`).

    Parameters
    ----------
    q : (N, 3) ndarray
        Unwrapped generalized coordinates (x, y, l) [d].
    i, j : int arrays
        Pair indices.
    L : float
        Box side [d].
    gamma : float
        Shear strain of the images [dimensionless]; the image offset is gamma L.

    Returns
    -------
    rx, ry : ndarrays
        Minimum-image separation components [d].
    k : ndarray
        Number of y images removed (float, integral values) [dimensionless].
    """
    rx, ry, k, _ = lees_edwards_separation(q, i, j, L, gamma * L)
    return rx, ry, k


def lees_edwards_separation(q, i, j, L, offset):
    """Minimum-image separation r_ij = r_i - r_j of the force kernel, vectorised [d].

    The image is the kernel's (``forces.pair_images``): k = floor((y_i - y_j)/L + 1/2) boxes
    in y, then m = floor((x_i - x_j - k offset)/L + 1/2) in x.  A pair without image
    (k = m = 0) is the plain difference (|r| < L/2, rounded to ulp(|r|)/2); across the
    boundary the values of size ~L are summed error-free (:func:`_two_sum`), so r_ij is rounded
    once, to ulp(|r|)/2, exactly as the kernel computes it (Sec. 3.2, App. H.2).

    Parameters
    ----------
    q : (N, 3) ndarray
        Unwrapped coordinates [d].
    i, j : int arrays
        Pair indices.
    L : float
        Box side [d].
    offset : float
        Lees–Edwards image offset gamma L [d].

    Returns
    -------
    rx, ry : ndarrays [d]
    k, m : ndarrays (float)
        Boxes crossed in y and, after the shift by k offset, in x: the image of j used is
        r_j + (k offset + m L, k L).
    """
    invL = 1.0 / L
    dx = q[i, 0] - q[j, 0]
    dy = q[i, 1] - q[j, 1]
    k = np.floor(dy * invL + 0.5)
    m = np.floor((dx - k * offset) * invL + 0.5)
    rx, ry = dx.copy(), dy.copy()
    b = (k != 0) | (m != 0)
    if np.any(b):
        qi, qj = q[i[b]], q[j[b]]
        sy, ey1 = _two_sum(qi[:, 1], -qj[:, 1])
        sy, ey2 = _two_sum(sy, -k[b] * L)
        sx, ex1 = _two_sum(qi[:, 0], -qj[:, 0])
        sx, ex2 = _two_sum(sx, -k[b] * offset)
        sx, ex3 = _two_sum(sx, -m[b] * L)
        rx[b] = sx + ((ex1 + ex2) + ex3)
        ry[b] = sy + (ey1 + ey2)
    return rx, ry, k, m


def _two_sum(a, b):
    """s = fl(a + b) and its exact rounding error (Knuth's TwoSum), elementwise."""
    s = a + b
    bb = s - a
    return s, (a - (s - bb)) + (b - bb)


def image_separation_exact(q, i, j, L, offset, rx_image):
    """r_ij = r_i - r_j to the image of ``rx_image`` (an already rounded minimum-image
    separation, e.g. from :func:`pair_separation`), summed error-free as the force kernel does.

    The plain sequence rounds q_i - q_j ~ L to ulp(L)/2 before the image is removed, so the
    normal n = r/|r| of a pair across the boundary carries an error ~ulp(L)/|r| that grows with
    the box; here the result is rounded once, to ulp(|r|)/2, i.e. the geometry the kernel used
    when it projected xi_T (Eq. 4.10).

    Parameters
    ----------
    q : (N, 3) ndarray
        Unwrapped coordinates [d].
    i, j : int arrays
        Pair indices.
    L, offset : float
        Box side and Lees–Edwards offset gamma L [d].
    rx_image : ndarray
        The x component of the rounded minimum-image separation of each pair [d]; with the y
        image count k = round((y_i - y_j - r^y) / L) it fixes the image.

    Returns
    -------
    rx, ry : ndarrays [d]
    """
    dy = q[i, 1] - q[j, 1]
    k = np.floor(dy / L + 0.5)
    dx = q[i, 0] - q[j, 0]
    m = np.round((dx - k * offset - rx_image) / L)
    sy, ey1 = _two_sum(q[i, 1], -q[j, 1])
    sy, ey2 = _two_sum(sy, -k * L)
    sx, ex1 = _two_sum(q[i, 0], -q[j, 0])
    sx, ex2 = _two_sum(sx, -k * offset)
    sx, ex3 = _two_sum(sx, -m * L)
    return sx + ((ex1 + ex2) + ex3), sy + (ey1 + ey2)
