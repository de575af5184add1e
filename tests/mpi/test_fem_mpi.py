"""FEM under mpirun -n 2 gives the same displacements as on one rank."""

import numpy as np
from mpi4py import MPI

from femdem.continuum.fem import FEMContinuum
from meshes import load, thick_cylinder

BCS = [
    ("traction", "inner", 1e6),
    ("roller", "xsym", 0),
    ("roller", "ysym", 1),
    ("roller", "bottom", 2),
    ("roller", "top", 2),
]


def solve_on(comm, degree, solver):
    path = thick_cylinder.build(size=0.15, comm=MPI.COMM_WORLD)
    c = FEMContinuum(load(path, comm), 1e9, 0.3, degree=degree, solver=solver, rtol=1e-14, bcs=BCS)
    c.solve()
    r = np.linspace(1.0, 2.0, 9)
    pts = np.c_[r * np.cos(0.4), r * np.sin(0.4), np.full_like(r, 0.1)]
    return c.displacement_at(c.locate(pts))


def test_two_ranks_equal_one_rank():
    world = MPI.COMM_WORLD
    assert world.size == 2
    for degree, solver in [(1, "direct"), (2, "iterative")]:
        u_par = solve_on(world, degree, solver)
        u_one = solve_on(MPI.COMM_SELF, degree, solver)
        assert np.abs(u_par - u_one).max() <= 1e-10 * np.abs(u_one).max()


def test_state_from_two_ranks_resumes_on_one():
    """A dynamic field saved under two ranks and read back on one continues as on two: the
    state is keyed by node position, not by the partition."""
    world = MPI.COMM_WORLD
    path = thick_cylinder.build(size=0.15, comm=world)

    def make(comm):
        c = FEMContinuum(
            load(path, comm),
            1e9,
            0.3,
            rho=2000.0,
            mode="dynamic",
            damping=100.0,
            bcs=[("roller", "bottom", 2)],
        )
        return c

    par = make(world)
    par.u.interpolate(lambda x: 1e-4 * np.array([x[1] * x[2], -x[0], x[0] * x[1]]))
    dt = 0.9 * par.stable_dt()
    for _ in range(20):
        par.advance(dt)
    st = world.bcast(par.state(), root=0)
    one = make(MPI.COMM_SELF)
    one.set_state(st)
    pts = np.c_[
        np.linspace(1.0, 2.0, 7) * np.cos(0.3),
        np.linspace(1.0, 2.0, 7) * np.sin(0.3),
        np.full(7, 0.2),
    ]
    assert (
        np.abs(one.displacement_at(one.locate(pts)) - par.displacement_at(par.locate(pts))).max()
        == 0.0
    )
    for _ in range(20):
        par.advance(dt)
        one.advance(dt)
    u_par, u_one = par.displacement_at(par.locate(pts)), one.displacement_at(one.locate(pts))
    assert np.abs(u_par - u_one).max() <= 1e-10 * np.abs(u_one).max()
    e_par, e_one = par.energy(), one.energy()
    assert abs(e_par["strain"] - e_one["strain"]) <= 1e-10 * e_one["strain"]
