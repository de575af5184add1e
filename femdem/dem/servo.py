"""Servo control of a wall to hold a target stress (PFC's servo mechanism)."""

import numpy as np

from ..errors import InputError, positive
from .walls import Cylinder, Plane


class Servo:
    """Moves ``wall`` so that the particles' stress on it approaches ``target`` (Pa, compression positive).

    The wall velocity is v = G (target - sigma) along the wall normal (towards the particles),
    with G = relax * A / (k_sum * dt) from the current wall-contact stiffness sum, so that one
    step would close a fraction ``relax`` of the stress error; |v| <= ``vmax`` (m/s).
    For a plane, ``area`` (m^2, a number or a callable of no arguments) must be given; a
    cylinder's lateral area is computed.
    """

    def __init__(self, wall, target, area=None, relax=0.5, vmax=np.inf):
        self.wall = wall
        self.target = float(target)
        self.relax = positive("Servo", "relax", relax)
        self.vmax = positive("Servo", "vmax", vmax, allow_inf=True)
        if isinstance(wall, Plane) and area is None:
            raise InputError("Servo on a Plane needs 'area' (m^2 or a callable returning it).")
        self._area = area

    def area(self):
        if self._area is None:
            return self.wall.area()
        return float(self._area() if callable(self._area) else self._area)

    def stress(self):
        """Current compressive stress of the particles on the wall, Pa."""
        return self.wall.normal_force / self.area()

    def update(self, dt):
        """Set the wall velocity from the last step's reaction."""
        err = self.target - self.stress()
        k = self.wall.stiffness
        if k > 0:
            speed = self.relax * self.area() * err / (k * dt)
        else:  # not touching yet: approach at the speed limit (or gently if unbounded)
            speed = self.vmax if np.isfinite(self.vmax) else 0.0
            speed = speed if err > 0 else -speed
        speed = float(np.clip(speed, -self.vmax, self.vmax))
        if isinstance(self.wall, Cylinder):
            # positive speed moves the wall towards the particles
            self.wall.radial_velocity = -speed if self.wall.inside else speed
        else:
            self.wall.velocity = speed * self.wall.normal
