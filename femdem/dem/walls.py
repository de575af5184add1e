"""Walls and rigid boundaries: infinite planes and finite cylinders with prescribed motion.

Each wall reports the force and moment (about its reference point) that the particles put
on it, the sum of the contact normal forces (N, compression positive; divided by an area it
is the wall stress a servo holds) and the sum of contact normal stiffnesses (N/m).
"""

import math

import numpy as np
from numba import njit

from ..errors import InputError, finite_array, positive

PLANE = 0
CYLINDER = 1
N_GEOM = 11   # point(3) direction(3) radius hmin hmax inside radial_velocity
N_REACT = 9   # force(3) moment(3) normal-force sum, stiffness sum, contact count


def _unit(owner, name, v):
    v = finite_array(owner, name, np.asarray(v, dtype=float).reshape(1, 3), (3,))[0]
    norm = np.linalg.norm(v)
    if norm == 0:
        raise InputError(f"{owner}: '{name}' must be a non-zero vector.")
    return v / norm


class Wall:
    kind = -1

    def __init__(self, velocity, material, name):
        self.velocity = finite_array(type(self).__name__, "velocity", np.asarray(velocity, float).reshape(1, 3), (3,))[0].copy()
        self.material = dict(material or {})
        self.name = name or type(self).__name__.lower()
        self.force = np.zeros(3)
        self.moment = np.zeros(3)
        self.normal_force = 0.0
        self.stiffness = 0.0
        self.contacts = 0

    def _set_reaction(self, react):
        self.force = react[0:3].copy()
        self.moment = react[3:6].copy()
        self.normal_force = float(react[6])
        self.stiffness = float(react[7])
        self.contacts = int(round(react[8]))


class Plane(Wall):
    """Infinite plane through ``point`` (m); ``normal`` points towards the particles.

    ``velocity`` (m/s) translates the plane; ``material`` is a dict for the contact law's
    wall parameters (e.g. ``{"mu": 0.0}``, or ``E``, ``nu`` for Hertz-Mindlin).
    """

    kind = PLANE

    def __init__(self, point, normal, velocity=(0, 0, 0), material=None, name=None):
        super().__init__(velocity, material, name)
        self.point = finite_array("Plane", "point", np.asarray(point, float).reshape(1, 3), (3,))[0].copy()
        self.normal = _unit("Plane", "normal", normal)

    def geometry(self):
        g = np.zeros(N_GEOM)
        g[0:3] = self.point
        g[3:6] = self.normal
        return g

    def advance(self, dt):
        self.point += self.velocity * dt

    def signed_distance(self, x):
        """Distance of points from the plane, positive on the particles' side, m."""
        return (np.asarray(x) - self.point) @ self.normal


class Cylinder(Wall):
    """Finite cylindrical wall: axis through ``center`` along ``axis``, radius ``radius`` (m),
    extent ``hmin`` <= (x - center).axis <= ``hmax``. Particles ``inside`` (default) or outside.

    ``velocity`` translates it; ``radial_velocity`` (m/s, positive outwards) changes the radius.
    """

    kind = CYLINDER

    def __init__(self, center, axis, radius, hmin, hmax, inside=True, velocity=(0, 0, 0),
                 radial_velocity=0.0, material=None, name=None):
        super().__init__(velocity, material, name)
        self.center = finite_array("Cylinder", "center", np.asarray(center, float).reshape(1, 3), (3,))[0].copy()
        self.axis = _unit("Cylinder", "axis", axis)
        self.radius = positive("Cylinder", "radius", radius)
        self.hmin, self.hmax = float(hmin), float(hmax)
        if not self.hmax > self.hmin:
            raise InputError(f"Cylinder: 'hmax' ({hmax}) must exceed 'hmin' ({hmin}).")
        self.inside = bool(inside)
        self.radial_velocity = float(radial_velocity)

    def geometry(self):
        g = np.zeros(N_GEOM)
        g[0:3] = self.center
        g[3:6] = self.axis
        g[6] = self.radius
        g[7] = self.hmin
        g[8] = self.hmax
        g[9] = 1.0 if self.inside else -1.0
        g[10] = self.radial_velocity
        return g

    def advance(self, dt):
        self.center += self.velocity * dt
        self.radius += self.radial_velocity * dt
        if self.radius <= 0:
            raise InputError(f"Cylinder '{self.name}': radius reached {self.radius:g} m; lower its radial_velocity.")

    def signed_distance(self, x):
        """Distance of points from the lateral surface, positive on the particles' side, m."""
        d = np.asarray(x) - self.center
        s = d @ self.axis
        rho = np.linalg.norm(d - np.outer(s, self.axis), axis=1)
        return self.radius - rho if self.inside else rho - self.radius

    def area(self):
        return 2.0 * math.pi * self.radius * (self.hmax - self.hmin)


@njit(cache=True, inline="always")
def wall_contact(kind, g, wv, x0, x1, x2, r):
    """Overlap (m), unit normal from the particle to the wall, and the wall's velocity at the
    contact point (m/s). Returns a non-positive overlap when out of reach."""
    if kind == PLANE:
        d = (x0 - g[0]) * g[3] + (x1 - g[1]) * g[4] + (x2 - g[2]) * g[5]
        return r - d, -g[3], -g[4], -g[5], wv[0], wv[1], wv[2]
    # cylinder
    d0 = x0 - g[0]
    d1 = x1 - g[1]
    d2 = x2 - g[2]
    s = d0 * g[3] + d1 * g[4] + d2 * g[5]
    if s < g[7] or s > g[8]:
        return -1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0
    p0 = d0 - s * g[3]
    p1 = d1 - s * g[4]
    p2 = d2 - s * g[5]
    rho = math.sqrt(p0 * p0 + p1 * p1 + p2 * p2)
    if rho == 0.0:
        return -1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0
    u0 = p0 / rho
    u1 = p1 / rho
    u2 = p2 / rho
    vr = g[10]
    if g[9] > 0.0:
        dist = g[6] - rho
        return r - dist, u0, u1, u2, wv[0] + vr * u0, wv[1] + vr * u1, wv[2] + vr * u2
    dist = rho - g[6]
    return r - dist, -u0, -u1, -u2, wv[0] + vr * u0, wv[1] + vr * u1, wv[2] + vr * u2
