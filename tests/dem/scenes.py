"""Small scenes shared by the DEM tests."""

import numpy as np

from femdem.dem import BondDamageLaw, LinearLaw, Particles, Plane, Simulation
from femdem.dem.softrock import SoftRock


def random_packing(n, ratio, box, seed, rmin=1.0):
    """n spheres with radii uniform in [rmin, ratio * rmin], random centres in a cube ``box`` wide
    (overlaps allowed: this is for neighbour tests)."""
    rng = np.random.default_rng(seed)
    r = rng.uniform(rmin, ratio * rmin, n)
    x = rng.uniform(0.0, box, (n, 3))
    return x, r


def box_walls(L, mu=None):
    mat = None if mu is None else {"mu": mu}
    return [
        Plane([0, 0, 0], [1, 0, 0], material=mat, name="x0"),
        Plane([L, 0, 0], [-1, 0, 0], material=mat, name="x1"),
        Plane([0, 0, 0], [0, 1, 0], material=mat, name="y0"),
        Plane([0, L, 0], [0, -1, 0], material=mat, name="y1"),
        Plane([0, 0, 0], [0, 0, 1], material=mat, name="z0"),
        Plane([0, 0, L], [0, 0, -1], material=mat, name="z1"),
    ]


def gas_in_box(n_side=4, seed=0, speed=0.5, law=None, gravity=(0.0, 0.0, -9.81), **options):
    """A loose lattice of polydisperse 1 mm spheres with random velocities in a closed 10 mm box."""
    rng = np.random.default_rng(seed)
    L = 0.01
    g = (np.arange(n_side) + 0.5) * L / n_side
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    r = rng.uniform(0.3e-3, 0.5e-3, len(x))
    v = rng.normal(0.0, speed, (len(x), 3))
    p = Particles(x, r, density=2500.0, velocities=v)
    law = law or LinearLaw(kn=1e3, mu=0.0)
    return Simulation(p, law, box_walls(L), gravity=gravity, **options)


def bonded_scene(parallel=None):
    """A bonded block crushed by a fast platen: bonds break, spins get locked."""
    rock = SoftRock()
    R = 0.5 * rock.d00 * 4
    rng = np.random.default_rng(5)
    g = np.arange(4) * 2 * R
    x = np.stack(np.meshgrid(g, g, g + R, indexing="ij"), -1).reshape(-1, 3) + rng.normal(
        0, 0.01 * R, (64, 3)
    )
    r = R * rng.uniform(0.97, 1.0, 64)
    p = Particles(x, r, density=rock.density)
    top = x[:, 2].max() + R
    walls = [Plane([0, 0, 0], [0, 0, 1]), Plane([0, 0, top], [0, 0, -1], velocity=(0, 0, -3.0))]
    sim = Simulation(p, BondDamageLaw(rock), walls, safety=0.5, skin=0.02 * R, parallel=parallel)
    pairs = np.argwhere(np.triu(np.linalg.norm(x[:, None] - x[None], axis=2) < 2.1 * R, 1))
    sim.bonds_installed = sim.install_bonds(pairs)
    return sim
