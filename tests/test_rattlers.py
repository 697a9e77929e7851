"""Unit tests of thesis_repro.analysis.rattlers (iterated removal, App. D.1)."""
import numpy as np
import pytest

from thesis_repro.kernel.neighbors import Contacts
from thesis_repro.kernel.packing import Packing
from thesis_repro.analysis.rattlers import coordination, find_rattlers


def _packing(xy, L=20.0, d=1.0):
    xy = np.asarray(xy, float)
    n = len(xy)
    q = np.zeros((n, 3))
    q[:, :2] = xy
    diam = np.full(n, d)
    mass = diam ** 2
    return Packing(q, np.zeros((n, 3)), diam, mass, mass * diam ** 2 / 8, L, 0.0, Contacts())


def test_star_cascade():
    """Centre with three leaves (Z = 1) plus an isolated grain: pass 1 removes the leaves and the
    isolated grain, pass 2 the centre (its Z has dropped from 3 to 0), pass 3 finds nothing."""
    c = np.array([10.0, 10.0])
    leaves = [c + 0.99 * np.array([np.cos(a), np.sin(a)]) for a in (0.0, 2.1, 4.2)]
    p = _packing([c, *leaves, [2.0, 2.0]])
    assert list(coordination(p)) == [3, 1, 1, 1, 0]
    r = find_rattlers(p, 2)
    assert r.rattler.all()
    assert r.removed_per_pass == [4, 1] and r.passes == 3


def test_triangle_chain_threshold():
    # triangle of mutually touching grains: Z = 2 each -> rattlers for Z_Th = 2, not for Z_Th = 1
    pts = [[10.0, 10.0], [10.99, 10.0], [10.495, 10.0 + 0.99 * np.sqrt(3) / 2]]
    p = _packing(pts)
    assert list(coordination(p)) == [2, 2, 2]
    assert find_rattlers(p, 2).count == 3
    assert find_rattlers(p, 1).count == 0
    assert np.array_equal(find_rattlers(p, 1).dof_mask(), np.ones(9, bool))


def test_backbone_is_self_consistent():
    import thesis_repro as tr
    p = tr.prepare(32, [0.86], tr.ContactModel(normal="hertz"), seed=3, increment=2e-2,
                   tol_intermediate=1e-10)[0.86]
    r = find_rattlers(p, 2)
    z = coordination(p, ~r.rattler)
    assert np.all(z[~r.rattler] > 2)           # every backbone grain keeps Z > Z_Th
    assert np.all(r.rattler[coordination(p) <= 2])


@pytest.mark.parametrize("bad", [-1, 1.5, True])
def test_bad_threshold(bad):
    p = _packing([[1.0, 1.0], [5.0, 5.0]])
    with pytest.raises(ValueError):
        find_rattlers(p, bad)


def test_backbone_jacobian_removes_the_rattlers_contacts():
    """The backbone Jacobian leaves out every contact of a rattler (App. D.1 removes the grains),
    so the two global translations of the backbone are exact zero modes (App. A, J e_x = 0):
    the row sums over x (and y) columns vanish to round-off (1e-12 of the largest entry, a few
    hundred additions of O(1) numbers).  Deleting only the rattler's rows and columns of the
    full J keeps its contacts' stiffness on the neighbours' diagonal, and the sums are of the
    order of that stiffness.  Between two backbone grains the blocks equal those of J."""
    import thesis_repro as tr
    from thesis_repro.analysis import matrices as mx
    from thesis_repro.kernel.model import thesis_hertz
    p = tr.prepare(32, [0.86], tr.ContactModel(normal="hertz"), seed=3, increment=2e-2,
                   tol_intermediate=1e-10)[0.86]
    model = thesis_hertz(1e-2)
    cg = mx.contact_geometry(p, model)
    grain = int(cg.i[0])                              # any grain with contacts
    rattler = np.zeros(p.n, bool)
    rattler[grain] = True
    keep = np.repeat(~rattler, 3)
    J = mx.jacobian(p, model).toarray()
    Jb = mx.backbone_jacobian(p, model, rattler).toarray()
    assert not Jb[~keep].any() and not Jb[:, ~keep].any()
    scale = np.abs(J).max()
    for axis in (0, 1):
        cols = keep & (np.arange(3 * p.n) % 3 == axis)
        assert np.abs(Jb[np.ix_(keep, cols)].sum(axis=1)).max() < 1e-12 * scale
        assert np.abs(J[np.ix_(keep, cols)].sum(axis=1)).max() > 1e-3 * scale
    nb = np.flatnonzero(~rattler)
    for a in nb[:8]:
        for b in nb[:8]:
            if a != b:
                blk = np.s_[3 * a:3 * a + 3, 3 * b:3 * b + 3]
                assert np.array_equal(Jb[blk], J[blk])
    with pytest.raises(ValueError, match="rattler"):
        mx.backbone_jacobian(p, model, rattler[:-1])
