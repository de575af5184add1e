"""Scenes the stable-step tests share (tests/dem/test_stability.py, test_eigen_step.py, and
the blow-up case of tests/cases/test_bad_arguments.py)."""

import numpy as np

from femdem.dem import LinearLaw, Particles, Plane, Simulation


def settled_column(n_side=4, layers=6, **options):
    """A simple-cubic column of touching spheres on a floor, loaded by gravity."""
    d = 1e-3
    g = np.arange(n_side) * d
    z = np.arange(layers) * d + 0.5 * d
    x = np.stack(np.meshgrid(g, g, z, indexing="ij"), -1).reshape(-1, 3)
    p = Particles(x, 0.5 * d, density=2500.0)
    law = LinearLaw(kn=1e4, mu=0.5)
    return Simulation(p, law, [Plane([0, 0, 0], [0, 0, 1])], gravity=(0, 0, -9.81), **options)


def falling_grains(**options):
    """A loose grid of grains, none within reach of another or of the floor, falling under
    gravity into a heap: the contact network stiffens as they land."""
    d = 1e-3
    g = np.arange(3) * 1.6 * d
    z = 3 * d + np.arange(5) * 1.6 * d
    x = np.stack(np.meshgrid(g, g, z, indexing="ij"), -1).reshape(-1, 3)
    rng = np.random.default_rng(2)
    x[:, :2] += rng.uniform(-0.1, 0.1, (len(x), 2)) * d
    law = LinearLaw(kn=1e4, mu=0.3)
    walls = [
        Plane([0, 0, 0], [0, 0, 1]),
        Plane([-d, 0, 0], [1, 0, 0]),
        Plane([4.2 * d, 0, 0], [-1, 0, 0]),
        Plane([0, -d, 0], [0, 1, 0]),
        Plane([0, 4.2 * d, 0], [0, -1, 0]),
    ]
    return Simulation(
        Particles(x, 0.5 * d, density=2500.0), law, walls, gravity=(0, 0, -9.81), **options
    )
