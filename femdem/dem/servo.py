"""Servo control of a wall to hold a target stress (PFC's servo mechanism): a fix."""

import math

import numpy as np

from ..errors import InputError, positive
from .fixes import Fix
from .walls import Cylinder, Plane


class Length:
    """A length read off the walls as they move (m): a cylinder's radius, or the distance
    ``b.point[axis] - a.point[axis]`` between two planes, plus a fixed ``offset`` (m; e.g.
    less the walls' activation gaps, to measure the sample inside them). Servo areas are
    products of these, so the compiled stepping can follow them without calling back into Python."""

    def __init__(self, a, slot, b=None, slot_b=0, offset=0.0):
        self.a, self.slot, self.b, self.slot_b = a, int(slot), b, int(slot_b)
        self.offset = float(offset)

    @staticmethod
    def radius(cylinder, offset=0.0):
        return Length(cylinder, 6, offset=offset)

    @staticmethod
    def gap(a, b, axis, offset=0.0):
        return Length(b, int(axis), a, int(axis), offset)

    def __call__(self):
        ga = self.a.geometry()
        return float(
            ga[self.slot]
            - (self.b.geometry()[self.slot_b] if self.b is not None else 0.0)
            + self.offset
        )


class Area:
    """``scale`` times the product of up to two ``Length``s (m^2)."""

    def __init__(self, scale, *lengths):
        if len(lengths) > 2:
            raise InputError("Area: at most two lengths.")
        self.scale = float(scale)
        self.lengths = list(lengths)

    def __call__(self):
        return self.scale * math.prod(L() for L in self.lengths)


class Servo(Fix):
    """Moves ``wall`` so that the particles' stress on it approaches ``target`` (Pa, compression
    positive).

    The wall velocity is v = G (target - sigma) along the wall normal (towards the particles),
    with G = relax * A / (k_sum * dt) from the current wall-contact stiffness sum, so that one
    step would close a fraction ``relax`` of the stress error; |v| <= ``vmax`` (m/s).
    For a plane, ``area`` (m^2) must be given: a number, an ``Area`` of lengths read off the
    walls, or any callable of no arguments (then the scene steps one step per compiled call,
    slower); a cylinder's lateral area is followed as its radius changes.
    """

    def __init__(self, wall, target, area=None, relax=0.5, vmax=np.inf):
        self.wall = wall
        self.target = float(target)
        self.relax = positive("Servo", "relax", relax)
        self.vmax = positive("Servo", "vmax", vmax, allow_inf=True)
        if isinstance(wall, Plane) and area is None:
            raise InputError(
                "Servo on a Plane needs 'area' (m^2, an Area, or a callable returning it)."
            )
        if area is None:
            area = Area(2.0 * math.pi * (wall.hmax - wall.hmin), Length.radius(wall))
        elif not callable(area):
            area = Area(positive("Servo", "area", area))
        self._area = area

    name = "servo"

    @property
    def compiled(self):
        """True when the area is an Area (the compiled stepping can follow it)."""
        return isinstance(self._area, Area)

    @property
    def between_steps(self):
        return not self.compiled  # (a callable area is read in Python after every step)

    def walls(self):
        lengths = self._area.lengths if self.compiled else []
        return [self.wall] + [w for L in lengths for w in (L.a, L.b) if w is not None]

    def install(self, sim):
        if not any(w is self.wall for w in sim.walls):
            raise InputError(
                f"Servo: its wall '{self.wall.name}' is not in the scene; add the wall first "
                "(Simulation walls= or add_wall)."
            )

    def end_of_step(self, sim):
        self.update(sim.dt)

    def area(self):
        return float(self._area())

    def stress(self):
        """Current compressive stress of the particles on the wall, Pa."""
        return self.wall.normal_force / self.area()

    def arrays(self, walls):
        """(ints, floats) rows of this servo for the compiled stepping, ``walls`` the scene's
        list."""
        index = {id(w): k for k, w in enumerate(walls)}
        missing = [w.name for w in self.walls() if id(w) not in index]
        if missing:
            raise InputError(
                f"Servo: wall(s) {missing} of the servo or its area are not in the scene; "
                "add them to the Simulation's walls."
            )
        ints = [index[id(self.wall)]]
        for L in (self._area.lengths + [None, None])[:2]:
            if L is None:
                ints += [-1, 0, -1, 0]
            else:
                ints += [
                    index[id(L.a)],
                    L.slot,
                    index[id(L.b)] if L.b is not None else -1,
                    L.slot_b,
                ]
        offsets = [L.offset for L in self._area.lengths] + [0.0, 0.0]
        return ints, [self.target, self.relax, self.vmax, self._area.scale, offsets[0], offsets[1]]

    def update(self, dt):
        """Set the wall velocity from the last step's reaction (the Python path, for a callable
        area)."""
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
