"""The matched lattice scenes shared by the coupling tests (femdem.dem.lattice)."""

import numpy as np
from mpi4py import MPI

from femdem.continuum.fdm import FDMContinuum
from femdem.continuum.fdm_grid import box_grid
from femdem.dem import Simulation
from femdem.dem.lattice import matched_law, simple_cubic

E, RHO, D = 1.0e8, 2000.0, 0.01  # Pa, kg/m^3, lattice spacing m


def lattice(lo, n, d=D, rho=RHO, overlap=0.0):
    return simple_cubic(lo, n, d, rho, overlap)


def lattice_sim(particles, local_damping=0.0, d=D, **options):
    return Simulation(
        particles, matched_law(E, d), local_damping=local_damping, skin=0.1 * d, **options
    )


def cube(n, backend="fdm", **options):
    """A continuum cube of n zones a side (h = d): the FDM grid, or a structured FEM mesh."""
    if backend == "fdm":
        xs = np.linspace(0.0, n * D, n + 1)
        return FDMContinuum(
            box_grid(xs, xs, xs), E, 0.0, rho=RHO, **{"comm": MPI.COMM_WORLD, **options}
        )

    from femdem.continuum.fem import FEMContinuum
    from meshes import load, prism

    mesh = prism.build(length=n * D, width=n * D, size=D, structured=True, comm=MPI.COMM_WORLD)
    return FEMContinuum(load(mesh, MPI.COMM_WORLD), E, 0.0, rho=RHO, **options)
