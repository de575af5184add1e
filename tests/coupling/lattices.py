"""The matched lattice scenes shared by the coupling tests (femdem.dem.lattice)."""

from femdem.dem import Simulation
from femdem.dem.lattice import matched_law, simple_cubic

E, RHO, D = 1.0e8, 2000.0, 0.01   # Pa, kg/m^3, lattice spacing m


def lattice(lo, n, d=D, rho=RHO, overlap=0.0):
    return simple_cubic(lo, n, d, rho, overlap)


def lattice_sim(particles, local_damping=0.0, d=D, **options):
    return Simulation(particles, matched_law(E, d), local_damping=local_damping, skin=0.1 * d, **options)
