"""The dolfinx FEM back-end against analytical answers (PHYSICS.md section 3)."""


import numpy as np
import pytest
import waves
from mpi4py import MPI

from femdem.continuum.fem import FEMContinuum
from femdem.errors import InputError
from meshes import load, prism, sphere_cavity, thick_cylinder

COMM = MPI.COMM_WORLD
E, NU = 1.0e9, 0.3
FACES = ["x0", "x1", "y0", "y1", "z0", "z1"]
GRAD = np.array([[1e-3, 2e-3, -1e-3], [0.5e-3, -2e-3, 1e-3], [3e-3, 1e-3, 0.5e-3]])


def affine(x):
    return (GRAD @ x) + np.array([[1e-3], [-2e-3], [0.5e-3]])


@pytest.fixture(scope="module")
def box():
    return load(prism.build(length=1.0, width=1.0, size=0.3, comm=COMM), COMM)


@pytest.mark.parametrize("degree", [1, 2])
@pytest.mark.parametrize("solver", ["direct", "iterative"])
def test_patch_affine_field_reproduced(box, degree, solver):
    c = FEMContinuum(box, E, NU, degree=degree, solver=solver, rtol=1e-14,
                     bcs=[("displacement", f, affine) for f in FACES])
    c.solve()
    pts = np.random.default_rng(0).uniform(0.05, 0.95, (50, 3))
    u = c.displacement_at(c.locate(pts))
    exact = affine(pts.T).T
    assert np.abs(u - exact).max() < 1e-10 * np.abs(exact).max()


def test_rigid_motions_make_no_nodal_forces(box):
    c = FEMContinuum(box, E, NU, degree=1, mode="dynamic")
    x = c.V.tabulate_dof_coordinates()[: c.n_owned]
    for k in range(6):
        u = np.zeros_like(x)
        if k < 3:
            u[:, k] = 1e-3
        else:
            i, j = [(0, 1), (1, 2), (2, 0)][k - 3]
            u[:, i], u[:, j] = -1e-3 * x[:, j], 1e-3 * x[:, i]
        c.u.x.array[: 3 * c.n_owned] = u.ravel()
        c.u.x.scatter_forward()
        f = c.K.createVecLeft()
        c.K.mult(c.u.x.petsc_vec, f)
        scale = E * 1e-3 * 0.3  # stress of a unit strain of 1e-3 on a cell face
        assert COMM.allreduce(np.abs(f.array).max(initial=0.0), op=MPI.MAX) < 1e-10 * scale


def lame_error(size, degree, solver="direct"):
    p, a, b = 1e6, 1.0, 2.0
    G = E / (2 * (1 + NU))
    md = load(thick_cylinder.build(a=a, b=b, size=size, order=degree, comm=COMM), COMM)
    c = FEMContinuum(md, E, NU, degree=degree, solver=solver,
                     bcs=[("traction", "inner", p), ("roller", "xsym", 0), ("roller", "ysym", 1),
                          ("roller", "bottom", 2), ("roller", "top", 2)])
    c.solve()
    r = np.linspace(a, b, 21)
    pts = np.c_[r * np.cos(0.6), r * np.sin(0.6), np.full_like(r, 0.125)]
    u = c.displacement_at(c.locate(pts))
    ur = u[:, 0] * np.cos(0.6) + u[:, 1] * np.sin(0.6)
    exact = p * a * a / (b * b - a * a) * ((1 - 2 * NU) * r + b * b / r) / (2 * G)
    return np.abs(ur - exact).max() / exact.max()


def test_lame_cylinder_error_and_rate():
    errs = [lame_error(h, 1) for h in (0.2, 0.1, 0.05)]
    assert errs[-1] < 0.01, errs
    rates = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all((rates > 1.6) & (rates < 2.6)), (errs, rates)  # P1 nodal error ~ h^2


def test_lame_p2_beats_p1_and_iterative_equals_direct():
    e1 = lame_error(0.1, 1)
    e2 = lame_error(0.1, 2)
    assert e2 < 0.25 * e1
    assert lame_error(0.1, 2, "iterative") == pytest.approx(e2, rel=1e-6, abs=1e-9)


def test_located_point_maps(box):
    c = FEMContinuum(box, E, NU, degree=2, mode="dynamic")
    c.u.interpolate(affine)
    pts = np.random.default_rng(1).uniform(0.0, 1.0, (40, 3))
    emb = c.locate(pts)
    assert np.allclose(c.displacement_at(emb), affine(pts.T).T, rtol=0, atol=1e-14)
    f = np.zeros((40, 3))
    f[7] = (1.0, 0.0, 0.0)
    c.add_point_forces(emb, f)
    total = COMM.allreduce(c._point_vec().array.reshape(-1, 3).sum(axis=0), op=MPI.SUM)
    assert np.allclose(total, (1.0, 0.0, 0.0), atol=1e-14)
    with pytest.raises(InputError, match=r"2 point\(s\) lie outside.*1: \[1.5"):
        c.locate(np.array([[0.5, 0.5, 0.5], [1.5, 0.5, 0.5], [0.5, -0.2, 0.5]]))


def test_missing_physical_group_is_named(box):
    with pytest.raises(InputError, match="no physical group 'base'"):
        FEMContinuum(box, E, NU, bcs=[("fixed", "base")])


def test_explicit_step_stability_and_energy(box):
    c = FEMContinuum(box, E, NU, rho=2000.0, degree=1, mode="dynamic")
    c.u.interpolate(lambda x: 1e-4 * np.sin(np.pi * x) * np.array([[1.0], [0.5], [0.2]]))
    dt = c.stable_dt()
    with pytest.raises(InputError, match="exceeds the stable step"):
        c.advance(1.1 * dt)
    c.advance(0.9 * dt)
    e0 = sum(c.energy()[k] for k in ("kinetic", "strain"))
    for _ in range(10_000):
        c.advance(0.9 * dt)
    e = c.energy()
    assert abs(e["kinetic"] + e["strain"] - e0) < 1e-6 * e0


@pytest.mark.parametrize("absorbing", [False, True])
def test_p_wave_speed_and_absorbing_end(absorbing):
    """A right-going pulse in a bar with lateral rollers (1-D strain), h = 0.25 m."""
    rho, L, h = 2000.0, 20.0, 0.25
    md = load(prism.build(length=L, width=h, size=h, comm=COMM), COMM)
    bcs = [("roller", "y0", 1), ("roller", "y1", 1), ("roller", "z0", 2), ("roller", "z1", 2)]
    if absorbing:
        bcs.append(("absorbing", "x1"))
    c = FEMContinuum(md, E, NU, rho=rho, mode="dynamic", bcs=bcs)
    cp = np.sqrt((E * NU / ((1 + NU) * (1 - 2 * NU)) + E / (1 + NU)) / rho)
    c.u.interpolate(lambda x: np.vstack([waves.pulse(x[0], cp)[0], 0 * x[0], 0 * x[0]]))
    c.v.interpolate(lambda x: np.vstack([waves.pulse(x[0], cp)[1], 0 * x[0], 0 * x[0]]))
    emb = c.locate(np.array([[p, h / 2, h / 2] for p in waves.PROBES]))
    waves.run_and_check(c, cp, 0.5 * c.stable_dt(), emb, absorbing)


def test_spherical_cavity_in_a_large_block():
    """u_r = p a^3 / (4 G r^2) within 2 % for a <= r <= 3a in an octant of a 12a block (P2)."""
    p, a, nu = 1e6, 1.0, 0.25
    G = E / (2 * (1 + nu))
    md = load(sphere_cavity.build(a=a, b=12.0, size=0.2, growth=0.2, order=2, comm=COMM), COMM)
    c = FEMContinuum(md, E, nu, degree=2, solver="iterative", rtol=1e-10,
                     bcs=[("traction", "cavity", p), ("roller", "xsym", 0), ("roller", "ysym", 1), ("roller", "zsym", 2)])
    c.solve()
    r = np.linspace(a, 3 * a, 9)
    d = np.ones(3) / np.sqrt(3)
    ur = c.displacement_at(c.locate(np.outer(r, d))) @ d
    assert np.abs(ur / (p * a**3 / (4 * G * r**2)) - 1).max() < 0.02


def test_pile_chamber_mesh_tags_and_volumes():
    import ufl
    from dolfinx import fem

    from meshes import pile_chamber
    R, H, r, d, t = 0.02, 0.03, 0.004, 0.012, 0.002
    md = load(pile_chamber.build(R, H, r, d, t, size=0.0015, growth=0.3, comm=COMM), COMM)
    assert {"dem", "overlap", "far", "outer", "base", "top"} <= set(md.physical_groups)
    dx = ufl.Measure("dx", domain=md.mesh, subdomain_data=md.cell_tags)
    vol = {k: COMM.allreduce(fem.assemble_scalar(fem.form(1.0 * dx(md.physical_groups[k].tag))))
           for k in ("dem", "overlap", "far")}
    assert vol["dem"] == pytest.approx(np.pi * r**2 * d, rel=0.02)  # faceted circle: a few per mille low
    assert vol["overlap"] == pytest.approx(np.pi * ((r + t) ** 2 * (d + t) - r**2 * d), rel=0.02)
    assert sum(vol.values()) == pytest.approx(np.pi * R**2 * H, rel=0.02)
    c = FEMContinuum(md, E, NU, bcs=[("fixed", "base"), ("traction", "top", 1e5)])
    c.solve()
    uz = c.displacement_at(c.locate(np.array([[0.0, 0.0, H]])))[0, 2]
    assert uz < 0  # the pressed top goes down


def test_weight_scales_stiffness_and_output(tmp_path, box):
    bcs = [("fixed", "x0"), ("traction", "x1", (1e6, 0.0, 0.0))]
    full = FEMContinuum(box, E, NU, bcs=bcs)
    full.solve()
    half = FEMContinuum(box, E, NU, bcs=bcs)
    half.set_weight(0.5)
    half.solve()
    assert np.abs(half.u.x.array - 2 * full.u.x.array).max() < 1e-9 * np.abs(full.u.x.array).max()
    half.write(str(tmp_path / "box.xdmf"))
    assert (tmp_path / "box.xdmf").exists()


def test_embedding_is_kept_while_points_stay_in_their_cells(box):
    c = FEMContinuum(box, E, NU, degree=2, mode="dynamic")
    c.u.interpolate(affine)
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


def test_state_resumes_bit_for_bit(box):
    def fresh():
        c = FEMContinuum(box, E, NU, rho=2000.0, degree=1, mode="dynamic", damping=50.0)
        c.u.interpolate(lambda x: 1e-4 * np.sin(np.pi * x) * np.array([[1.0], [0.5], [0.2]]))
        return c
    dt = 0.9 * fresh().stable_dt()
    straight = fresh()
    for _ in range(40):
        straight.advance(dt)
    first = fresh()
    for _ in range(20):
        first.advance(dt)
    st = first.state()
    again = FEMContinuum(box, E, NU, rho=2000.0, degree=1, mode="dynamic", damping=50.0)
    again.set_state(st)
    for _ in range(20):
        again.advance(dt)
    assert np.array_equal(again.u.x.array, straight.u.x.array)
    assert np.array_equal(again.v.x.array, straight.v.x.array)
    assert again.energy() == straight.energy()
    with pytest.raises(InputError, match="degree-2"):
        FEMContinuum(box, E, NU, degree=2, mode="dynamic").set_state(st)
