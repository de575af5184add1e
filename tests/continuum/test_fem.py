"""What only the dolfinx back-end has: P2, CG, its stiffness matrix, the pile chamber mesh
(the shared checks are in test_contract.py)."""

import numpy as np
import pytest
import test_contract as contract
from mpi4py import MPI

from femdem.continuum.fem import FEMContinuum
from meshes import load, prism, thick_cylinder

COMM = MPI.COMM_WORLD
E, NU = 1.0e9, 0.3
FACES = ["x0", "x1", "y0", "y1", "z0", "z1"]
GRAD = np.array([[1e-3, 2e-3, -1e-3], [0.5e-3, -2e-3, 1e-3], [3e-3, 1e-3, 0.5e-3]])


def affine(x):
    return (GRAD @ x) + np.array([[1e-3], [-2e-3], [0.5e-3]])


@pytest.fixture(scope="module")
def box():
    return load(prism.build(length=1.0, width=1.0, size=0.3, comm=COMM), COMM)


@pytest.mark.parametrize("degree, solver", [(1, "iterative"), (2, "direct"), (2, "iterative")])
def test_patch_affine_field_reproduced_by_every_variant(box, degree, solver):
    """P2 and CG as well (P1 with LU is in the contract tests)."""
    c = FEMContinuum(
        box,
        E,
        NU,
        degree=degree,
        solver=solver,
        rtol=1e-14,
        bcs=[("displacement", f, affine) for f in FACES],
    )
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
    md = load(thick_cylinder.build(a=1.0, b=2.0, size=size, order=degree, comm=COMM), COMM)
    return contract.lame_error(
        FEMContinuum(md, E, NU, degree=degree, solver=solver, bcs=contract.LAME_BCS), tol=None
    )


def test_lame_p2_beats_p1_and_iterative_equals_direct():
    e1 = lame_error(0.1, 1)
    e2 = lame_error(0.1, 2)
    assert e2 < 0.25 * e1
    assert lame_error(0.1, 2, "iterative") == pytest.approx(e2, rel=1e-6, abs=1e-9)


def test_pile_chamber_mesh_tags_and_volumes():
    import ufl
    from dolfinx import fem

    from meshes import pile_chamber

    R, H, r, d, t = 0.02, 0.03, 0.004, 0.012, 0.002
    md = load(pile_chamber.build(R, H, r, d, t, size=0.0015, growth=0.3, comm=COMM), COMM)
    assert {"dem", "overlap", "far", "outer", "base", "top"} <= set(md.physical_groups)
    dx = ufl.Measure("dx", domain=md.mesh, subdomain_data=md.cell_tags)
    vol = {
        k: COMM.allreduce(fem.assemble_scalar(fem.form(1.0 * dx(md.physical_groups[k].tag))))
        for k in ("dem", "overlap", "far")
    }
    # faceted circle: a few per mille low
    assert vol["dem"] == pytest.approx(np.pi * r**2 * d, rel=0.02)
    assert vol["overlap"] == pytest.approx(np.pi * ((r + t) ** 2 * (d + t) - r**2 * d), rel=0.02)
    assert sum(vol.values()) == pytest.approx(np.pi * R**2 * H, rel=0.02)
    c = FEMContinuum(md, E, NU, bcs=[("fixed", "base"), ("traction", "top", 1e5)])
    c.solve()
    uz = c.displacement_at(c.locate(np.array([[0.0, 0.0, H]])))[0, 2]
    assert uz < 0  # the pressed top goes down


@pytest.mark.parametrize("absorbing, damping", [(False, 0.0), (True, 0.0), (False, 300.0)])
def test_compiled_explicit_step_equals_petscs(box, absorbing, damping):
    """On one rank the dynamic step runs compiled over the assembled K; PETSc's vector calls
    (compiled=False) are its reference: the same fields and energy books to roundoff over 200
    steps with a fixed face, a traction, point loads that change every step, and dashpots or
    mass-proportional damping."""
    if COMM.size > 1:
        pytest.skip("the compiled step is the one-rank path")
    bcs = [("fixed", "z0"), ("traction", "z1", [0.0, 2e5, -1e6])] + (
        [("absorbing", "x1")] if absorbing else []
    )
    runs = [
        FEMContinuum(
            box,
            E,
            NU,
            rho=2000.0,
            degree=1,
            mode="dynamic",
            bcs=bcs,
            damping=damping,
            compiled=flag,
        )
        for flag in (True, False)
    ]
    pts = np.random.default_rng(1).uniform(0.1, 0.9, (7, 3))
    embs = [c.locate(pts) for c in runs]
    dt = 0.5 * runs[0].stable_dt()
    for k in range(200):
        f = np.outer(np.sin(0.1 * k + np.arange(7)), [1e3, -2e3, 5e2])
        for c, emb in zip(runs, embs):
            c.clear_point_forces()
            c.add_point_forces(emb, f)
            c.advance(dt)
    a, b = runs
    scale_u = np.abs(b.u.x.array).max()
    assert scale_u > 0 and np.abs(a.u.x.array - b.u.x.array).max() < 1e-12 * scale_u
    assert np.abs(a.v.x.array - b.v.x.array).max() < 1e-12 * np.abs(b.v.x.array).max()
    ea, eb = a.energy(), b.energy()
    for key in ("kinetic", "strain", "work", "dissipated"):
        assert ea[key] == pytest.approx(eb[key], rel=1e-11, abs=1e-12 * abs(eb["work"]))
    assert (eb["dissipated"] > 0) == (absorbing or damping > 0)
