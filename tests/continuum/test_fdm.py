"""What only the FLAC-style grid has: its tetrahedral overlays, zone forces, multi-block grids
and switched-off zones (the shared checks are in test_contract.py)."""

import math

import numpy as np
import pytest
from mpi4py import MPI

from femdem.continuum.fdm import TETS, FDMContinuum, _internal_forces, _zone_forces
from femdem.continuum.fdm_grid import box_grid, sector_grid, sphere_shell_grid, trilinear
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


def test_grid_forces_from_stored_geometry_equal_the_zone_by_zone_reference():
    """The step's forces use each zone's tetrahedra's gradients found once at set-up; zone by
    zone from the corners (``_zone_forces``, in colour order) they are the same to the bit,
    with zones switched off and weighted, on one chunk and on many."""
    grid = sector_grid(np.linspace(0.1, 1.0, 6), np.linspace(0.0, 1.3, 5) ** 1.2, 90.0, 6)
    c = FDMContinuum(grid, E, NU, comm=MPI.COMM_SELF, mode="dynamic")
    rng = np.random.default_rng(5)
    c.set_weight(lambda x: np.where(x[2] > 0.9, 0.0, np.where(x[0] > 0.5, 0.5, 1.0)))
    u = rng.standard_normal(c.u.shape) * 1e-3
    ref = np.zeros_like(u)
    energy = 0.0
    for z in c.colors:
        if c.w[z] <= 0.0:
            continue
        nodes = c.zone_nodes[z]
        F = np.zeros((8, 3))
        energy += _zone_forces(
            grid.x[nodes].copy(),
            u[nodes].copy(),
            TETS,
            c.bulk * c.w[z],
            c.shear * c.w[z],
            F,
            np.empty((5, 4, 3)),
            np.empty(5),
            np.empty((5, 6)),
        )
        ref[nodes] += F
    for nchunks in (1, 7):
        f = np.full_like(u, np.nan)
        s = _internal_forces(
            c.grads,
            c.vol,
            u,
            c.zone_nodes,
            c.colors,
            c.color_start,
            c.w,
            TETS,
            c.bulk,
            c.shear,
            f,
            nchunks,
        )
        assert np.array_equal(f, ref)
        assert s == pytest.approx(energy, rel=1e-12)
    assert (c.w == 0).any() and (c.w == 0.5).any()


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


@pytest.mark.parametrize("angle", [90.0, 180.0, 360.0])
def test_sector_with_axis_squares_is_filled_glued_and_passes_the_patch_test(angle):
    """The axis filled by a square block a quarter: the zones tile the faceted sector (no
    hole, no overlap, every tetrahedron the right way round), any point inside is found and
    interpolated to itself, and an affine field on the faces is reproduced inside."""
    q = int(angle // 90)
    nt, R, H = 6 * q, 2.5, 1.0
    g = sector_grid(np.array([1.0, 1.6, R]), np.linspace(0.0, H, 4) ** 1.2, angle, nt, 0.45)
    from femdem.continuum.fdm import _tet_gradients

    grads, vols = np.empty((4, 3)), []
    for nodes in g.zone_nodes:
        vols += [_tet_gradients(g.x[nodes], TETS[o, t], grads) for o in range(2) for t in range(5)]
    assert min(vols) > 0.0
    polygon = 0.5 * R**2 * math.sin(math.radians(angle) / nt) * nt
    assert sum(vols) / 2 == pytest.approx(polygon * H, rel=1e-12)
    rng = np.random.default_rng(2)
    r, t = np.sqrt(rng.uniform(0.0, 2.3**2, 400)), rng.uniform(0.0, math.radians(angle), 400)
    pts = np.c_[r * np.cos(t), r * np.sin(t), rng.uniform(0.0, H, 400)]
    cells, xi = g.locate_cells(pts)
    assert np.all(cells >= 0) and np.all((xi >= 0.0) & (xi <= 1.0))
    N, _ = trilinear(xi)
    assert np.abs(np.einsum("pl,pla->pa", N, g.x[g.zone_nodes[cells]]) - pts).max() < 1e-12
    faces = g.face_names
    assert "inner" not in faces and ("ysym" in faces) == (angle < 360.0)
    # the blocks' colours merged where they can be: each still a set of zones sharing no node
    assert g.zone_colors.max() + 1 < 8 * len(g.blocks)
    for k in range(g.zone_colors.max() + 1):
        nodes = g.zone_nodes[g.zone_colors == k].ravel()
        assert nodes.size and np.unique(nodes).size == nodes.size
    c = FDMContinuum(
        g, E, NU, bcs=[("displacement", f, affine) for f in faces], comm=MPI.COMM_WORLD
    )
    c.solve(tol=1e-10)
    inner = np.setdiff1d(np.arange(g.n_nodes), np.concatenate([g.face_nodes(f) for f in faces]))
    assert inner.size > 0
    assert np.abs(c.u[inner] - affine(g.x[inner].T).T).max() < 1e-9 * np.abs(affine(g.x.T)).max()


def test_points_in_switched_off_zones_are_refused():
    c = FDMContinuum(graded_box(), E, NU, mode="dynamic", comm=MPI.COMM_WORLD)
    c.set_weight(lambda x: np.where(np.linalg.norm(x - 0.5, axis=0) < 0.3, 0.0, 1.0))
    with pytest.raises(InputError, match="switched-off zones"):
        c.locate(np.array([[0.5, 0.5, 0.5]]))
    # a point on the face shared with an active zone is kept
    assert c.locate(np.array([[0.5, 0.5, 0.0]])).n_points == 1
