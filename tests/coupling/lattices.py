"""Coupled scenes shared by the coupling tests and cases: a simple-cubic DEM lattice whose
elastic constants match an isotropic continuum with nu = 0: normal springs kn = E d give
C11 = kn / d = E, C12 = 0; a shear strain eps_xy shifts a neighbour by eps_xy d across the
contact (grains do not spin in pure shear), so sigma_xy = ks eps_xy / d = 2 C44 eps_xy and
isotropy (C11 - C12 = 2 C44) needs ks = kn."""

import numpy as np

from femdem.dem import LinearLaw, Particles, Simulation

E, RHO, D = 1.0e8, 2000.0, 0.01   # Pa, kg/m^3, lattice spacing m


def lattice(lo, n, d=D, rho=RHO, overlap=0.0):
    """Simple cubic lattice of n = (nx, ny, nz) particles from corner ``lo`` (first centre at
    lo + d/2), each with the mass of its d^3 cell of continuum; radii d/2 (1 + overlap)."""
    idx = np.stack(np.meshgrid(*[np.arange(k) for k in n], indexing="ij"), -1).reshape(-1, 3)
    x = np.asarray(lo, float) + (idx + 0.5) * d
    r = np.full(len(x), 0.5 * d * (1.0 + overlap))
    return Particles(x, r, masses=np.full(len(x), rho * d**3))


def lattice_sim(particles, local_damping=0.0, d=D, **options):
    law = LinearLaw(kn=E * d, ks=E * d, mu=100.0)
    return Simulation(particles, law, local_damping=local_damping, skin=0.1 * d, **options)
