"""What only the FLAC-style grid has: its tetrahedral overlays, zone forces, multi-block grids
and switched-off zones (the shared checks are in test_contract.py)."""

import numpy as np
import pytest
from mpi4py import MPI

from femdem.continuum.fdm import TETS, FDMContinuum, _zone_forces
from femdem.continuum.fdm_grid import box_grid, sphere_shell_grid
from femdem.errors import InputError

E, NU = 1.0e9, 0.3
FACES = ["x0", "x1", "y0", "y1", "z0", "z1"]
GRAD = np.array([[1e-3, 2e-3, -1e-3], [0.5e-3, -2e-3, 1e-3], [3e-3, 1e-3, 0.5e-3]])


def affine(x):
    return (GRAD @ x) + np.array([[1e-3], [-2e-3], [0.5e-3]])


def graded_box():
    return box_grid(np.linspace(0, 1, 5), np.array([0, 0.2, 0.5, 1.0]), np.linspace(0, 1, 4) ** 1.3)


def test_two_overlays_of_five_tets_fill_the_zone():
    assert sorted(map(sorted, TETS[0].tolist())) != sorted(map(sorted, TETS[1].tolist()))
    X = np.array([[l & 1, (l >> 1) & 1, (l >> 2) & 1] for l in range(8)], float) * [2.0, 3.0, 0.5]
    from femdem.continuum.fdm import _tet_gradients

    g = np.empty((4, 3))
    for o in range(2):
        assert sum(_tet_gradients(X, TETS[o, t], g) for t in range(5)) == pytest.approx(3.0)


@pytest.mark.parametrize("k", range(6))
def test_rigid_motions_make_no_forces(k):
    X = (
        np.array([[l & 1, (l >> 1) & 1, (l >> 2) & 1] for l in range(8)], float) * [1.0, 2.0, 0.7]
        + 0.3
    )
    U = np.zeros_like(X)
    if k < 3:
        U[:, k] = 1e-3
    else:
        i, j = [(0, 1), (1, 2), (2, 0)][k - 3]
        U[:, i], U[:, j] = -1e-3 * X[:, j], 1e-3 * X[:, i]
    F = np.zeros((8, 3))
    energy = _zone_forces(
        X, U, TETS, 1e9, 1e9, F, np.empty((5, 4, 3)), np.empty(5), np.empty((5, 6))
    )
    assert np.abs(F).max() < 1e-12 * 1e9 * 1e-3 and abs(energy) < 1e-12


def shell_points(n, seed):
    """Random points of the octant shell 1.2 < r < 5 (all three blocks)."""
    rng = np.random.default_rng(seed)
    d = np.abs(rng.normal(size=(n, 3)))
    return d / np.linalg.norm(d, axis=1)[:, None] * rng.uniform(1.2, 5.0, (n, 1))


def test_sphere_shell_blocks_are_glued_and_pass_the_patch_test(tmp_path):
    nr, nt = 4, 3
    g = sphere_shell_grid(1.0, 6.0, nr, nt, ratio=1.3)
    # three blocks, three seams of two blocks, one line shared by all three
    assert g.n_nodes == 3 * (nr + 1) * (nt + 1) ** 2 - 3 * (nr + 1) * (nt + 1) + (nr + 1)
    faces = ["inner", "outer", "xsym", "ysym", "zsym"]
    c = FDMContinuum(
        g, E, NU, bcs=[("displacement", f, affine) for f in faces], comm=MPI.COMM_WORLD
    )
    c.solve(tol=1e-9)
    inner = np.setdiff1d(np.arange(g.n_nodes), np.concatenate([g.face_nodes(f) for f in faces]))
    assert inner.size == (nr - 1) * (3 * nt**2 - 3 * nt + 1)  # the same count, off the faces
    assert np.abs(c.u[inner] - affine(g.x[inner].T).T).max() < 1e-9 * np.abs(affine(g.x.T)).max()
    pts = shell_points(40, 3)
    emb = c.locate(pts)
    assert (
        np.abs(c.displacement_at(emb) - affine(pts.T).T).max() < 1e-9 * np.abs(affine(g.x.T)).max()
    )
    c.write(str(tmp_path / "shell.vtu"))
    assert (tmp_path / "shell.vtu").stat().st_size > 1000


def test_points_in_switched_off_zones_are_refused():
    c = FDMContinuum(graded_box(), E, NU, mode="dynamic", comm=MPI.COMM_WORLD)
    c.set_weight(lambda x: np.where(np.linalg.norm(x - 0.5, axis=0) < 0.3, 0.0, 1.0))
    with pytest.raises(InputError, match="switched-off zones"):
        c.locate(np.array([[0.5, 0.5, 0.5]]))
    # a point on the face shared with an active zone is kept
    assert c.locate(np.array([[0.5, 0.5, 0.0]])).n_points == 1
