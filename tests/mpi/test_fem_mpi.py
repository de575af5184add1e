"""FEM under mpirun -n 2 gives the same displacements as on one rank."""

import os
import sys

import numpy as np
from mpi4py import MPI

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
from meshes import load, thick_cylinder  # noqa: E402

from femdem.continuum.fem import FEMContinuum  # noqa: E402

BCS = [("traction", "inner", 1e6), ("roller", "xsym", 0), ("roller", "ysym", 1),
       ("roller", "bottom", 2), ("roller", "top", 2)]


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
