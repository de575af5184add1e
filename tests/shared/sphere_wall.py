"""A wall kind made outside femdem, as a user would make one: a sphere holding the particles
inside it (a bowl) or keeping them out. One module: the Wall subclass, its compiled contact
function and the registration (femdem.dem.walls.register_kind)."""

import math

import numpy as np
from numba import njit

from femdem.dem.walls import Wall, register_kind


class Sphere(Wall):
    """A sphere of ``radius`` (m) about ``center``; the particles inside (default) or outside."""

    def __init__(
        self, center, radius, inside=True, velocity=(0, 0, 0), material=None, name=None, gap=0.0
    ):
        super().__init__(velocity, material, name, gap)
        self.center = np.asarray(center, float).copy()
        self.radius = float(radius)
        self.inside = bool(inside)

    def geometry(self):
        g = self._blank()
        g[0:3] = self.center
        g[6] = self.radius
        g[9] = 1.0 if self.inside else -1.0
        return g

    def set_geometry(self, g, v):
        self.center[:] = g[0:3]
        self.velocity[:] = v

    def signed_distance(self, x):
        d = np.linalg.norm(np.asarray(x) - self.center, axis=1)
        return self.radius - d if self.inside else d - self.radius


@njit(cache=True, inline="always")
def sphere_contact(g, wv, x0, x1, x2, r):
    """Overlap, normal from the particle to the sphere, the wall's velocity, part 0."""
    d0 = x0 - g[0]
    d1 = x1 - g[1]
    d2 = x2 - g[2]
    dist = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    if dist == 0.0:
        return -1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0
    u0 = d0 / dist
    u1 = d1 / dist
    u2 = d2 / dist
    if g[9] > 0.0:
        return r - (g[6] - dist), u0, u1, u2, wv[0], wv[1], wv[2], 0
    return r - (dist - g[6]), -u0, -u1, -u2, wv[0], wv[1], wv[2], 0


SPHERE = register_kind(Sphere, sphere_contact)
