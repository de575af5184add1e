"""Simple-cubic lattices whose elastic constants match an isotropic continuum with nu = 0
(coupling verification: patch tests, bars, waves).

Normal springs kn = E d give C11 = kn / d = E and C12 = 0. A shear strain eps_xy shifts a
neighbour by eps_xy d across the contact (grains do not spin in pure shear), so
sigma_xy = ks eps_xy / d = 2 C44 eps_xy, and isotropy (C11 - C12 = 2 C44) needs ks = kn.
"""

import numpy as np

from ..errors import InputError, positive
from .laws import LinearLaw
from .particles import Particles


def simple_cubic(lo, n, d, rho, overlap=0.0):
    """Lattice of n = (nx, ny, nz) grains of spacing ``d`` (m) from corner ``lo`` (first
    centre at lo + d/2), each with the mass of its d^3 cell of a continuum of density ``rho``
    (kg/m^3); radii d/2 (1 + overlap), so overlap > 0 pre-compresses every contact."""
    positive("simple_cubic", "d", d)
    n = tuple(int(k) for k in n)
    if len(n) != 3 or min(n) < 1:
        raise InputError(f"simple_cubic: 'n' must be three positive counts, got {n}.")
    idx = np.stack(np.meshgrid(*[np.arange(k) for k in n], indexing="ij"), -1).reshape(-1, 3)
    x = np.asarray(lo, float) + (idx + 0.5) * d
    r = np.full(len(x), 0.5 * d * (1.0 + overlap))
    return Particles(x, r, masses=np.full(len(x), rho * d**3))


def matched_law(E, d, mu=100.0):
    """Linear contacts that make a simple-cubic lattice of spacing d an isotropic medium of
    Young's modulus E (Pa) and nu = 0; friction high enough that nothing slides."""
    kn = positive("matched_law", "E", E) * positive("matched_law", "d", d)
    return LinearLaw(kn=kn, ks=kn, mu=mu)
