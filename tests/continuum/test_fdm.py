"""The FLAC-style FDM back-end: the same verification as the FEM back-end (PHYSICS.md section 3)."""

import numpy as np
import pytest
import waves
from mpi4py import MPI

from femdem.continuum import make
from femdem.continuum.fdm import TETS, FDMContinuum, _zone_forces
from femdem.continuum.fdm_grid import annulus_grid, box_grid, graded, sphere_shell_grid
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


def test_patch_affine_field_reproduced():
    c = make("fdm", graded_box(), E, NU, bcs=[("displacement", f, affine) for f in FACES], comm=MPI.COMM_WORLD)
    c.solve(tol=1e-8)
    pts = np.random.default_rng(0).uniform(0.05, 0.95, (50, 3))
    u = c.displacement_at(c.locate(pts))
    exact = affine(pts.T).T
    assert np.abs(u - exact).max() < 1e-10 * np.abs(exact).max()


@pytest.mark.parametrize("k", range(6))
def test_rigid_motions_make_no_forces(k):
    X = np.array([[l & 1, (l >> 1) & 1, (l >> 2) & 1] for l in range(8)], float) * [1.0, 2.0, 0.7] + 0.3
    U = np.zeros_like(X)
    if k < 3:
        U[:, k] = 1e-3
    else:
        i, j = [(0, 1), (1, 2), (2, 0)][k - 3]
        U[:, i], U[:, j] = -1e-3 * X[:, j], 1e-3 * X[:, i]
    F = np.zeros((8, 3))
    energy = _zone_forces(X, U, TETS, 1e9, 1e9, F, np.empty((5, 4, 3)), np.empty(5), np.empty((5, 6)))
    assert np.abs(F).max() < 1e-12 * 1e9 * 1e-3 and abs(energy) < 1e-12


def lame_error(nr):
    p, a, b = 1e6, 1.0, 2.0
    G = E / (2 * (1 + NU))
    c = FDMContinuum(annulus_grid(a, b, 0.25, nr, 2 * nr, 1), E, NU,
                     bcs=[("traction", "inner", p), ("roller", "xsym", 0), ("roller", "ysym", 1),
                          ("roller", "bottom", 2), ("roller", "top", 2)], comm=MPI.COMM_WORLD)
    c.solve(tol=1e-8)
    r = np.linspace(a, b, 21)
    pts = np.c_[r * np.cos(0.6), r * np.sin(0.6), np.full_like(r, 0.125)]
    u = c.displacement_at(c.locate(pts))
    ur = u[:, 0] * np.cos(0.6) + u[:, 1] * np.sin(0.6)
    exact = p * a * a / (b * b - a * a) * ((1 - 2 * NU) * r + b * b / r) / (2 * G)
    return np.abs(ur - exact).max() / exact.max()


def test_lame_cylinder_error_and_rate():
    errs = [lame_error(n) for n in (4, 8, 16)]
    assert errs[-1] < 0.01, errs
    rates = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all((rates > 1.6) & (rates < 2.6)), (errs, rates)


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
    c = FDMContinuum(g, E, NU, bcs=[("displacement", f, affine) for f in faces], comm=MPI.COMM_WORLD)
    c.solve(tol=1e-9)
    inner = np.setdiff1d(np.arange(g.n_nodes), np.concatenate([g.face_nodes(f) for f in faces]))
    assert inner.size == (nr - 1) * (3 * nt**2 - 3 * nt + 1)  # the same count, off the faces
    assert np.abs(c.u[inner] - affine(g.x[inner].T).T).max() < 1e-9 * np.abs(affine(g.x.T)).max()
    pts = shell_points(40, 3)
    emb = c.locate(pts)
    assert np.abs(c.displacement_at(emb) - affine(pts.T).T).max() < 1e-9 * np.abs(affine(g.x.T)).max()
    c.write(str(tmp_path / "shell.vtu"))
    assert (tmp_path / "shell.vtu").stat().st_size > 1000


def test_spherical_cavity():
    """Pressure p in a spherical cavity of radius a in a 12a block (octant, free outer faces):
    u_r = p a^3 / (4 G r^2) within 2 % for a <= r <= 3a, on the diagonal (where the three
    blocks meet), inside one block and on a symmetry axis."""
    p, a = 1e6, 1.0
    G = E / (2 * (1 + NU))
    c = FDMContinuum(sphere_shell_grid(a, 12 * a, 24, 8, ratio=1.12), E, NU,
                     bcs=[("traction", "inner", p), ("roller", "xsym", 0), ("roller", "ysym", 1), ("roller", "zsym", 2)], comm=MPI.COMM_WORLD)
    c.solve(tol=1e-8)
    r = np.linspace(a, 3 * a, 9)
    for d in ([1.0, 1.0, 1.0], [1.0, 0.3, 0.1], [0.0, 0.0, 1.0]):
        d = np.array(d) / np.linalg.norm(d)
        ur = c.displacement_at(c.locate(np.outer(r, d))) @ d
        assert np.abs(ur / (p * a**3 / (4 * G * r**2)) - 1).max() < 0.02, (d, ur)


def test_located_point_maps_and_errors():
    c = FDMContinuum(graded_box(), E, NU, mode="dynamic", comm=MPI.COMM_WORLD)
    c.u[:] = affine(c.grid.x.T).T
    pts = np.random.default_rng(1).uniform(0.0, 1.0, (40, 3))
    emb = c.locate(pts)
    assert np.allclose(c.displacement_at(emb), affine(pts.T).T, rtol=0, atol=1e-15)
    f = np.zeros((40, 3))
    f[3] = (0.0, 1.0, 0.0)
    c.add_point_forces(emb, f)
    assert np.allclose(c.f_point.sum(axis=0), (0.0, 1.0, 0.0), atol=1e-15)
    with pytest.raises(InputError, match=r"1 point\(s\) lie outside.*1: \[1.5"):
        c.locate(np.array([[0.5, 0.5, 0.5], [1.5, 0.5, 0.5]]))
    c.set_weight(lambda x: np.where(np.linalg.norm(x - 0.5, axis=0) < 0.3, 0.0, 1.0))
    with pytest.raises(InputError, match="switched-off zones"):
        c.locate(np.array([[0.5, 0.5, 0.5]]))
    with pytest.raises(InputError, match="no face 'base'"):
        FDMContinuum(graded_box(), E, NU, bcs=[("fixed", "base")], comm=MPI.COMM_WORLD)


def test_explicit_step_stability_and_energy():
    c = FDMContinuum(graded_box(), E, NU, rho=2000.0, mode="dynamic", comm=MPI.COMM_WORLD)
    c.u[:] = 1e-4 * np.sin(np.pi * c.grid.x) * np.array([1.0, 0.5, 0.2])
    dt = c.stable_dt()
    with pytest.raises(InputError, match="exceeds the stable step"):
        c.advance(1.1 * dt)
    c.advance(0.9 * dt)
    e0 = c.energy()["kinetic"] + c.energy()["strain"]
    for _ in range(10_000):
        c.advance(0.9 * dt)
    e = c.energy()
    assert abs(e["kinetic"] + e["strain"] - e0) < 1e-6 * e0


@pytest.mark.parametrize("absorbing", [False, True])
def test_p_wave_speed_and_absorbing_end(absorbing):
    """As for the FEM, with h = 0.125 m: eight zones per pulse width (at four, lumped-mass
    dispersion slows the pulse by 1.3 %)."""
    rho, L, h = 2000.0, 20.0, 0.25
    g = box_grid(graded(0.0, L, 160), np.array([0.0, h]), np.array([0.0, h]))
    bcs = [("roller", "y0", 1), ("roller", "y1", 1), ("roller", "z0", 2), ("roller", "z1", 2)]
    if absorbing:
        bcs.append(("absorbing", "x1"))
    c = FDMContinuum(g, E, NU, rho=rho, mode="dynamic", bcs=bcs, comm=MPI.COMM_WORLD)
    cp = np.sqrt((E * NU / ((1 + NU) * (1 - 2 * NU)) + E / (1 + NU)) / rho)
    c.u[:, 0], c.v[:, 0] = waves.pulse(g.x[:, 0], cp)
    emb = c.locate(np.array([[p, h / 2, h / 2] for p in waves.PROBES]))
    waves.run_and_check(c, cp, 0.5 * c.stable_dt(), emb, absorbing)


def test_weight_scales_stiffness_and_output(tmp_path):
    """w = 0.5 everywhere halves the stiffness: the Lame displacement doubles."""
    args = (annulus_grid(1.0, 2.0, 0.25, 6, 12, 1), E, NU)
    bcs = [("traction", "inner", 1e6), ("roller", "xsym", 0), ("roller", "ysym", 1), ("roller", "bottom", 2), ("roller", "top", 2)]
    full = FDMContinuum(*args, bcs=bcs, comm=MPI.COMM_WORLD)
    full.solve(tol=1e-9)
    half = FDMContinuum(*args, bcs=bcs, comm=MPI.COMM_WORLD)
    half.set_weight(0.5)
    half.solve(tol=1e-9)
    assert np.abs(half.u - 2 * full.u).max() < 1e-6 * np.abs(full.u).max()
    half.write(str(tmp_path / "lame.vts"))
    assert (tmp_path / "lame.vts").stat().st_size > 1000


def test_embedding_is_kept_while_points_stay_in_their_cells():
    c = FDMContinuum(graded_box(), E, NU, mode="dynamic", comm=MPI.COMM_WORLD)
    c.u[:] = affine(c.grid.x.T).T
    pts = np.random.default_rng(2).uniform(0.1, 0.9, (30, 3))
    emb = c.locate(pts)
    moved = pts + 1e-9
    again = c.locate(moved, previous=emb)
    assert again.reused and np.array_equal(again.cells, emb.cells)
    assert np.allclose(c.displacement_at(again), affine(moved.T).T, rtol=0, atol=1e-14)
    far = pts.copy()
    far[0] = (0.95, 0.95, 0.95) if np.linalg.norm(pts[0] - 0.95) > 0.3 else (0.05, 0.05, 0.05)
    fresh = c.locate(far, previous=emb)
    assert not fresh.reused
    assert np.allclose(c.displacement_at(fresh), affine(far.T).T, rtol=0, atol=1e-14)


def test_state_resumes_bit_for_bit():
    def fresh():
        c = FDMContinuum(graded_box(), E, NU, rho=2000.0, mode="dynamic", damping=50.0, comm=MPI.COMM_WORLD)
        c.u[:] = 1e-4 * np.sin(np.pi * c.grid.x) * np.array([1.0, 0.5, 0.2])
        return c
    dt = 0.9 * fresh().stable_dt()
    straight, first = fresh(), fresh()
    for _ in range(40):
        straight.advance(dt)
    for _ in range(20):
        first.advance(dt)
    st = first.state()
    again = FDMContinuum(graded_box(), E, NU, rho=2000.0, mode="dynamic", damping=50.0, comm=MPI.COMM_WORLD)
    again.set_state(st)
    for _ in range(20):
        again.advance(dt)
    assert np.array_equal(again.u, straight.u) and np.array_equal(again.v, straight.v)
    assert again.energy() == straight.energy()
    with pytest.raises(InputError, match="FDM grid of"):
        again.set_state({**st, "n_nodes": st["n_nodes"] + 1})
