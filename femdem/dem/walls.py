"""Walls and rigid bodies with prescribed motion: infinite planes, finite cylinders, and
bodies of revolution (a polyline profile turned about an axis: the cone-ended pile).

Each wall reports the force and moment (about its reference point) that the particles put
on it, the sum of the contact normal forces (N, compression positive; divided by an area it
is the wall stress a servo holds), the sum of contact normal stiffnesses (N/m), and the
force on its first part (a body of revolution: the segments of its tip; other walls have
one part).

A wall kind is a plug-in: a Wall subclass (its geometry row, its motion, the signed distance
for the start-up checks and the wall lists) and one compiled contact function, registered
together by ``register_kind``. The three built-in kinds register themselves below; a kind of
one's own is registered the same way from its own module (docs/dem.md), and the
compiled kernels then reach it through ``wall_contact_function()``, the dispatcher over every
registered kind. Walls move rigidly at their velocity; the built-in cylinder also changes its
radius.
"""

import functools
import math

import numpy as np
from numba import njit

from ..errors import InputError, finite_array, positive
from .binding import bind, unbound

# the built-in kinds' numbers (registered in this order at the end of this module)
PLANE = 0
CYLINDER = 1
REVOLUTION = 2
MAX_KINDS = 8  # kinds the dispatcher holds, the built-in ones included
MAX_VERTICES = 8
# plane/cylinder: point(3) direction(3) radius hmin hmax inside radial_velocity;
# revolution: point(3) axis(3) n_vertices n_tip (rho, s) per vertex; every kind, after
# these: its activation gap, then the velocity (3) and radial velocity it moved with over
# its last step (the ledger books a wall's work with the force at both ends of its move)
GAP = 8 + 2 * MAX_VERTICES
PREV = GAP + 1
N_GEOM = PREV + 4
# force(3) moment(3) normal-force sum, stiffness sum, contact count, force on part 0 (3)
N_REACT = 12


def _unit(owner, name, v):
    v = finite_array(owner, name, np.asarray(v, dtype=float).reshape(1, 3), (3,))[0]
    norm = np.linalg.norm(v)
    if norm == 0:
        raise InputError(f"{owner}: '{name}' must be a non-zero vector.")
    return v / norm


class Wall:
    """Base of the wall kinds, and the parameters every kind takes.

    Parameters
    ----------
    velocity : 3 floats, optional
        Translation velocity, m/s (default at rest).
    material : dict, optional
        The contact law's wall parameters (e.g. ``{"mu": 0.0}``, or ``E``, ``nu`` for
        Hertz-Mindlin; the law's ``wall_material_keys``).
    name : str, optional
        Its name in reports and errors (default the kind's).
    gap : float, optional
        The activation gap, m, >= 0: the contact acts while the particle's surface is within
        ``gap`` of the wall, with overlap gap - distance (the soft-rock authors' grain-wall far
        field); 0 (default): on touch.
    """

    kind = -1
    # (velocity (3), radial velocity) of its last step in a Simulation; None before one (a
    # class default, so walls pickled without it load)
    moved = None

    def __init__(self, velocity, material, name, gap=0.0):
        self.gap = positive(type(self).__name__, "gap", gap, allow_zero=True)
        self.velocity = finite_array(
            type(self).__name__, "velocity", np.asarray(velocity, float).reshape(1, 3), (3,)
        )[0].copy()
        self.material = dict(material or {})
        self.name = name or type(self).__name__.lower()
        self.force = np.zeros(3)
        self.moment = np.zeros(3)
        self.normal_force = 0.0
        self.stiffness = 0.0
        self.contacts = 0

    def set_geometry(self, g, v):
        """Take the geometry row ``g`` (N_GEOM values) and velocity ``v`` (m/s) that the
        Simulation's compiled stepping moved this wall to."""
        raise NotImplementedError

    def set_reaction(self, react):
        """Take the reaction the Simulation's last call summed for this wall (N_REACT values:
        force N, moment N m about the origin, normal force N, stiffness N/m, contacts)."""
        r = react.copy()  # (one copy; the attributes are views of it)
        self.force = r[0:3]
        self.moment = r[3:6]
        self.normal_force = float(r[6])
        self.stiffness = float(r[7])
        self.contacts = int(r[8] + 0.5)  # (a count, held as a float)
        self.part_force = r[9:12]

    def overlap_check(self, x, r):
        """Overlap (m, >0 where a particle of centre x and radius r is in contact, the
        activation gap counted) of every particle, for the start-up checks (Python, vectorised)."""
        return r + self.gap - self.signed_distance(x)

    def near(self, x, r, margin):
        """Particles whose gap to the wall's (unbounded) surface is under ``margin`` plus the
        activation gap (m): the wall's contact list. A cylinder's height limits are ignored (a
        superset)."""
        return self.signed_distance(x) - r < margin + self.gap

    def radial_speed(self):
        """Rate of change of the wall's radius (m/s; 0 for a wall without one)."""
        return 0.0

    def _blank(self):
        """A geometry row holding the activation gap and the last step's motion (the
        current velocity before the first step)."""
        g = np.zeros(N_GEOM)
        g[GAP] = self.gap
        if self.moved is None:
            g[PREV : PREV + 3] = self.velocity
            g[PREV + 3] = self.radial_speed()
        else:
            g[PREV : PREV + 4] = self.moved
        return g

    def displacement(self, g, ref):
        """How far the surface of geometry ``g`` may have moved from ``ref`` (m)."""
        return math.sqrt((g[0] - ref[0]) ** 2 + (g[1] - ref[1]) ** 2 + (g[2] - ref[2]) ** 2)


class Plane(Wall):
    """Infinite plane through ``point``; ``normal`` points towards the particles.

    Parameters
    ----------
    point : 3 floats
        A point of the plane, m.
    normal : 3 floats
        Its normal towards the particles (normalised here).
    velocity, material, name, gap : optional
        As every wall's (``Wall``).
    """

    def __init__(self, point, normal, velocity=(0, 0, 0), material=None, name=None, gap=0.0):
        super().__init__(velocity, material, name, gap)
        self.point = finite_array("Plane", "point", np.asarray(point, float).reshape(1, 3), (3,))[
            0
        ].copy()
        self.normal = _unit("Plane", "normal", normal)

    def geometry(self):
        g = self._blank()
        g[0:3] = self.point
        g[3:6] = self.normal
        return g

    def advance(self, dt):
        self.point += self.velocity * dt

    def set_geometry(self, g, v):
        self.point[:] = g[0:3]
        self.velocity[:] = v

    def signed_distance(self, x):
        """Distance of points from the plane, positive on the particles' side, m."""
        return (np.asarray(x) - self.point) @ self.normal


class Cylinder(Wall):
    """Finite cylindrical wall: axis through ``center`` along ``axis``.

    Parameters
    ----------
    center : 3 floats
        A point of the axis, m.
    axis : 3 floats
        The axis direction (normalised here).
    radius : float
        m.
    hmin, hmax : float
        Its extent along the axis from ``center``, m: hmin <= (x - center).axis <= hmax.
    inside : bool, optional
        Particles inside (default) or outside.
    radial_velocity : float, optional
        Rate of change of the radius, m/s, positive outwards (default 0).
    velocity, material, name, gap : optional
        As every wall's (``Wall``).
    """

    def __init__(
        self,
        center,
        axis,
        radius,
        hmin,
        hmax,
        inside=True,
        velocity=(0, 0, 0),
        radial_velocity=0.0,
        material=None,
        name=None,
        gap=0.0,
    ):
        super().__init__(velocity, material, name, gap)
        self.center = finite_array(
            "Cylinder", "center", np.asarray(center, float).reshape(1, 3), (3,)
        )[0].copy()
        self.axis = _unit("Cylinder", "axis", axis)
        self.radius = positive("Cylinder", "radius", radius)
        self.hmin, self.hmax = float(hmin), float(hmax)
        if not self.hmax > self.hmin:
            raise InputError(f"Cylinder: 'hmax' ({hmax}) must exceed 'hmin' ({hmin}).")
        self.inside = bool(inside)
        self.radial_velocity = float(radial_velocity)

    def geometry(self):
        g = self._blank()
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
            raise InputError(
                f"Cylinder '{self.name}': radius reached {self.radius:g} m; lower its "
                "radial_velocity."
            )

    def radial_speed(self):
        return self.radial_velocity

    def set_geometry(self, g, v):
        self.center[:] = g[0:3]
        self.radius = float(g[6])
        self.radial_velocity = float(g[10])
        self.velocity[:] = v

    def signed_distance(self, x):
        """Distance of points from the lateral surface, positive on the particles' side, m."""
        d = np.asarray(x) - self.center
        s = d @ self.axis
        rho = np.linalg.norm(d - np.outer(s, self.axis), axis=1)
        return self.radius - rho if self.inside else rho - self.radius

    def overlap_check(self, x, r):
        s = (np.asarray(x) - self.center) @ self.axis
        return np.where(
            (s >= self.hmin) & (s <= self.hmax), r + self.gap - self.signed_distance(x), -np.inf
        )

    def area(self):
        return 2.0 * math.pi * self.radius * (self.hmax - self.hmin)

    def displacement(self, g, ref):
        return super().displacement(g, ref) + abs(g[6] - ref[6])


class Revolution(Wall):
    """A rigid body of revolution: the profile polyline ``profile`` = [(rho, s), ...] (m;
    rho >= 0 the distance from the axis, s the position along ``axis`` from ``point``),
    turned about the axis through ``point``; the body is the solid inside, particles are
    outside. The first ``n_tip`` segments are its tip: their force is reported apart
    (``tip_force``; ``shaft_force`` is the rest). A particle touching two segments at a
    convex edge has one contact, with the closest point of the whole profile. Moves at
    ``velocity`` (translation, m/s). At most 8 vertices, counting the caps: a profile whose
    first or last vertex lies off the axis is closed there by a flat cap to the axis (a cap
    before the first vertex belongs to the tip), so every point is inside or outside a
    closed solid and a grain that travels past an end meets the cap.

    Parameters
    ----------
    point : 3 floats
        The origin of the axis, m.
    axis : 3 floats
        The axis direction (normalised here).
    profile : sequence of (rho, s)
        2 to 8 vertices, m.
    n_tip : int, optional
        The profile's first segments that make the tip (default 1).
    velocity, material, name, gap : optional
        As every wall's (``Wall``).
    """

    def __init__(
        self, point, axis, profile, n_tip=1, velocity=(0, 0, 0), material=None, name=None, gap=0.0
    ):
        super().__init__(velocity, material, name, gap)
        self.point = finite_array(
            "Revolution", "point", np.asarray(point, float).reshape(1, 3), (3,)
        )[0].copy()
        self.axis = _unit("Revolution", "axis", axis)
        prof = np.asarray(profile, float)
        if prof.ndim != 2 or prof.shape[1] != 2 or not 2 <= prof.shape[0] <= MAX_VERTICES:
            raise InputError(
                f"Revolution: 'profile' must be 2..{MAX_VERTICES} (rho, s) vertices, got shape "
                f"{prof.shape}."
            )
        finite_array("Revolution", "profile", prof, (2,))
        if np.any(prof[:, 0] < 0):
            raise InputError("Revolution: the profile's rho (distance from the axis) must be >= 0.")
        if np.any(np.hypot(*np.diff(prof, axis=0).T) == 0):
            raise InputError(
                "Revolution: the profile has two equal consecutive vertices; drop one."
            )
        if not 0 <= int(n_tip) <= prof.shape[0] - 1:
            raise InputError(
                f"Revolution: 'n_tip' must lie in 0..{prof.shape[0] - 1} (segments), got {n_tip}."
            )
        n_tip = int(n_tip)
        # an open end would count every point beyond its last vertex as inside the body
        if prof[0, 0] > 0.0:
            prof = np.vstack([[0.0, prof[0, 1]], prof])
            n_tip += 1
        if prof[-1, 0] > 0.0:
            prof = np.vstack([prof, [0.0, prof[-1, 1]]])
        if prof.shape[0] > MAX_VERTICES:
            raise InputError(
                f"Revolution: the profile closed to the axis has {prof.shape[0]} vertices, more "
                "than "
                f"{MAX_VERTICES}; give fewer vertices or start and end it on the axis (rho = 0)."
            )
        self.profile = prof.copy()
        self.n_tip = n_tip
        self.part_force = np.zeros(3)

    @property
    def tip_force(self):
        """Force of the particles on the tip segments, N (3)."""
        return self.part_force

    @property
    def shaft_force(self):
        """Force of the particles on the other segments, N (3)."""
        return self.force - self.part_force

    def geometry(self):
        g = self._blank()
        g[0:3] = self.point
        g[3:6] = self.axis
        g[6] = self.profile.shape[0]
        g[7] = self.n_tip
        g[8 : 8 + self.profile.size] = self.profile.ravel()
        return g

    def advance(self, dt):
        self.point += self.velocity * dt

    def set_geometry(self, g, v):
        self.point[:] = g[0:3]
        self.velocity[:] = v

    def signed_distance(self, x):
        """Distance of points from the body's surface, positive outside, m."""
        d = np.asarray(x, float).reshape(-1, 3) - self.point
        s = d @ self.axis
        rho = np.linalg.norm(d - np.outer(s, self.axis), axis=1)
        best = np.full(s.size, np.inf)
        sign = np.ones(s.size)
        for a, b in zip(self.profile[:-1], self.profile[1:]):
            e = b - a
            t = np.clip(((rho - a[0]) * e[0] + (s - a[1]) * e[1]) / (e @ e), 0.0, 1.0)
            q0, q1 = a[0] + t * e[0], a[1] + t * e[1]
            dist = np.hypot(rho - q0, s - q1)
            closer = dist < best
            # outward normal of a segment walked with the solid on its left: (e1, -e0)
            side = (rho - q0) * e[1] - (s - q1) * e[0]
            best = np.where(closer, dist, best)
            sign = np.where(closer, np.where(side >= 0, 1.0, -1.0), sign)
        return sign * best


class SpeedRamp:
    """A wall brought up to speed along a fixed direction: from time ``t0`` (s) its speed
    grows linearly to ``speed`` (m/s) over ``duration`` (s), and is never under 1 % of
    ``speed`` at ``t0`` itself (a wall at rest makes no progress). The wall's velocity is
    set once per call of ``apply`` (once per continuum step in a coupled run, in Python or in
    the compiled loop); ``row()`` is what the compiled loop reads."""

    def __init__(self, wall, direction, speed, t0, duration):
        self.wall = wall
        self.direction = np.asarray(direction, float).reshape(3).copy()
        self.speed, self.t0, self.duration = float(speed), float(t0), float(duration)

    def speed_at(self, t):
        """The speed at time ``t`` (s), m/s."""
        elapsed = t - self.t0
        v = self.speed * min(1.0, elapsed / self.duration) if self.duration > 0 else self.speed
        return max(v, 0.01 * self.speed) if elapsed == 0 else v

    def apply(self, t):
        """Set the wall's velocity for time ``t``; returns whether it is still ramping."""
        v = self.speed_at(t)
        self.wall.velocity[:] = v * self.direction
        return v != self.speed

    def row(self, walls):
        """[the wall's index in ``walls``, the direction (3), speed, t0, duration]."""
        return np.array(
            [float(walls.index(self.wall)), *self.direction, self.speed, self.t0, self.duration]
        )


@njit(cache=True, inline="always")
def plane_contact(g, wv, x0, x1, x2, r):
    """Plane: overlap, normal to the wall, wall velocity, part 0."""
    d = (x0 - g[0]) * g[3] + (x1 - g[1]) * g[4] + (x2 - g[2]) * g[5]
    return r - d, -g[3], -g[4], -g[5], wv[0], wv[1], wv[2], 0


@njit(cache=True, inline="always")
def cylinder_contact(g, wv, x0, x1, x2, r):
    """Finite cylinder, particles inside or outside; radial wall velocity included."""
    d0 = x0 - g[0]
    d1 = x1 - g[1]
    d2 = x2 - g[2]
    s = d0 * g[3] + d1 * g[4] + d2 * g[5]
    if s < g[7] or s > g[8]:
        return -1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0
    p0 = d0 - s * g[3]
    p1 = d1 - s * g[4]
    p2 = d2 - s * g[5]
    rho = math.sqrt(p0 * p0 + p1 * p1 + p2 * p2)
    if rho == 0.0:
        return -1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0
    u0 = p0 / rho
    u1 = p1 / rho
    u2 = p2 / rho
    vr = g[10]
    if g[9] > 0.0:
        dist = g[6] - rho
        return r - dist, u0, u1, u2, wv[0] + vr * u0, wv[1] + vr * u1, wv[2] + vr * u2, 0
    dist = rho - g[6]
    return r - dist, -u0, -u1, -u2, wv[0] + vr * u0, wv[1] + vr * u1, wv[2] + vr * u2, 0


@njit(cache=True, inline="always")
def revolution_contact(g, wv, x0, x1, x2, r):
    """Body of revolution: the closest point of the profile in the particle's meridian
    plane; part 0 when it lies on a tip segment. A centre on the axis takes the radial
    direction (1, 0, 0) x axis-free."""
    d0 = x0 - g[0]
    d1 = x1 - g[1]
    d2 = x2 - g[2]
    s = d0 * g[3] + d1 * g[4] + d2 * g[5]
    p0 = d0 - s * g[3]
    p1 = d1 - s * g[4]
    p2 = d2 - s * g[5]
    rho = math.sqrt(p0 * p0 + p1 * p1 + p2 * p2)
    if rho > 0.0:
        u0 = p0 / rho
        u1 = p1 / rho
        u2 = p2 / rho
    else:  # on the axis: any radial direction
        if abs(g[3]) < 0.9:
            u0, u1, u2 = 1.0 - g[3] * g[3], -g[3] * g[4], -g[3] * g[5]
        else:
            u0, u1, u2 = -g[4] * g[3], 1.0 - g[4] * g[4], -g[4] * g[5]
        nu = math.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
        u0 /= nu
        u1 /= nu
        u2 /= nu
    nv = int(g[6])
    best = 1e300
    q_rho = 0.0
    q_s = 0.0
    side = 1.0
    part = 1
    for k in range(nv - 1):
        a0 = g[8 + 2 * k]
        a1 = g[9 + 2 * k]
        e0 = g[10 + 2 * k] - a0
        e1 = g[11 + 2 * k] - a1
        t = ((rho - a0) * e0 + (s - a1) * e1) / (e0 * e0 + e1 * e1)
        t = min(max(t, 0.0), 1.0)
        c0 = a0 + t * e0
        c1 = a1 + t * e1
        dist = math.sqrt((rho - c0) ** 2 + (s - c1) ** 2)
        if dist < best:
            best = dist
            q_rho = c0
            q_s = c1
            side = 1.0 if (rho - c0) * e1 - (s - c1) * e0 >= 0.0 else -1.0
            part = 0 if k < int(g[7]) else 1
    if best > 0.0:
        # unit vector in the meridian plane from the particle towards the profile point
        m_r = (q_rho - rho) / best
        m_s = (q_s - s) / best
    else:
        m_r = -1.0
        m_s = 0.0
    n0 = side * (m_r * u0 + m_s * g[3])
    n1 = side * (m_r * u1 + m_s * g[4])
    n2 = side * (m_r * u2 + m_s * g[5])
    return r - side * best, n0, n1, n2, wv[0], wv[1], wv[2], part


# ---------------------------------------------------------------------- the kinds' registry
_KINDS = []  # (Wall subclass, its compiled contact function), by kind number


def register_kind(cls, contact):
    """Make the Wall subclass ``cls`` a wall kind whose contacts ``contact`` computes, and
    set ``cls.kind`` to its number (the next free one; a class registered before keeps its
    own). Returns the number.

    Parameters
    ----------
    cls : type
        A subclass of ``Wall`` with ``geometry()`` (its row of N_GEOM values, from
        ``Wall._blank()``: the slots before GAP are the kind's own), ``set_geometry(g, v)``,
        ``signed_distance(x)`` (m, positive on the particles' side) and, if it is not a
        plain translation, ``displacement(g, ref)``.
    contact : Numba function
        ``contact(g, wv, x0, x1, x2, r)`` of the geometry row ``g``, the wall's velocity
        ``wv`` (m/s) and a particle's centre and radius (m): (overlap (m; not positive: out
        of reach), the unit normal from the particle to the wall (3), the wall's velocity at
        the contact point (3, m/s), the part hit (0 or 1)), compiled with
        ``@njit(cache=True, inline="always")`` in a module of its own (so that the kernels
        bound to it are cached on disk)."""
    if not (isinstance(cls, type) and issubclass(cls, Wall)):
        raise InputError(
            f"register_kind: 'cls' must be a subclass of femdem.dem.walls.Wall, got {cls!r}."
        )
    for k, (c, _) in enumerate(_KINDS):
        if c is cls:
            return k
    if not hasattr(contact, "py_func"):
        raise InputError(
            "register_kind: 'contact' must be a Numba function (@njit(cache=True, "
            'inline="always")).'
        )
    if len(_KINDS) >= MAX_KINDS:
        raise InputError(
            f"register_kind: {MAX_KINDS} wall kinds are registered already ("
            f"{', '.join(c.__name__ for c, _ in _KINDS)}); that is as many as the kernels hold."
        )
    cls.kind = len(_KINDS)
    _KINDS.append((cls, contact))
    return cls.kind


def kinds():
    """The registered wall kinds' classes, by kind number."""
    return [c for c, _ in _KINDS]


@njit(cache=True, inline="always")
def _no_contact(g, wv, x0, x1, x2, r):
    """A slot no kind holds: out of reach."""
    return -1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0


# the slots of the dispatcher, which ``wall_contact_function`` binds
contact0 = contact1 = contact2 = contact3 = contact4 = contact5 = contact6 = contact7 = unbound


def _wall_contact(kind, g, wv, x0, x1, x2, r):
    """Overlap (m), unit normal from the particle to the wall, the wall's velocity at the
    contact point (m/s) and the part hit (0 or 1) of a wall of ``kind``. A non-positive
    overlap: out of reach."""
    if kind == 0:
        return contact0(g, wv, x0, x1, x2, r)
    if kind == 1:
        return contact1(g, wv, x0, x1, x2, r)
    if kind == 2:
        return contact2(g, wv, x0, x1, x2, r)
    if kind == 3:
        return contact3(g, wv, x0, x1, x2, r)
    if kind == 4:
        return contact4(g, wv, x0, x1, x2, r)
    if kind == 5:
        return contact5(g, wv, x0, x1, x2, r)
    if kind == 6:
        return contact6(g, wv, x0, x1, x2, r)
    return contact7(g, wv, x0, x1, x2, r)


@functools.cache
def _dispatcher(contacts):
    slots = {
        f"contact{k}": contacts[k] if k < len(contacts) else _no_contact for k in range(MAX_KINDS)
    }
    return bind(_wall_contact, "inline", **slots)


def wall_contact_function():
    """The compiled ``wall_contact(kind, g, wv, x0, x1, x2, r)`` over the kinds registered
    now (``_wall_contact``; inlined where it is called). Kernels that meet walls bind it."""
    return _dispatcher(tuple(c for _, c in _KINDS))


def cone_pile(
    diameter,
    tip_z,
    apex_angle=60.0,
    length=None,
    axis_xy=(0.0, 0.0),
    velocity=(0, 0, 0),
    material=None,
    name="pile",
):
    """A rigid cone-ended pile along z, pointing down: apex at (axis_xy, tip_z), cone of
    ``apex_angle`` (degrees, full angle) up to the shoulder, then a shaft of ``diameter``
    (m) up to ``length`` above the apex (default 20 diameters), closed there by a flat
    head. One Revolution wall: the cone is its tip part, the shaft and head the rest."""
    positive("cone_pile", "diameter", diameter)
    if not 0.0 < apex_angle < 180.0:
        raise InputError(f"cone_pile: 'apex_angle' must lie in (0, 180) degrees, got {apex_angle}.")
    R = 0.5 * diameter
    h = R / math.tan(math.radians(0.5 * apex_angle))
    length = 20.0 * diameter if length is None else positive("cone_pile", "length", length)
    if length <= h:
        raise InputError(
            f"cone_pile: 'length' {length:.4g} m must exceed the cone height {h:.4g} m."
        )
    pile = Revolution(
        [axis_xy[0], axis_xy[1], tip_z],
        [0, 0, 1],
        [(0.0, 0.0), (R, h), (R, length)],
        n_tip=1,
        velocity=velocity,
        material=material,
        name=name,
    )
    pile.diameter, pile.cone_height = float(diameter), float(h)
    return pile


for _cls, _contact in (
    (Plane, plane_contact),
    (Cylinder, cylinder_contact),
    (Revolution, revolution_contact),
):
    register_kind(_cls, _contact)
assert (Plane.kind, Cylinder.kind, Revolution.kind) == (PLANE, CYLINDER, REVOLUTION)
