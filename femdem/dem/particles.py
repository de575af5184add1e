"""Spheres as a structure of arrays (positions, velocities, spins, radii, masses, flags)."""

import numpy as np

from ..errors import InputError, finite_array

# Per-particle flags (bit field, uint8).
FIXED = np.uint8(1)  # does not move; infinite mass for contacts
SPIN_LOCKED = np.uint8(2)  # spin held at zero
# velocity prescribed from outside (e.g. by the continuum); forces do not move it
DRIVEN = np.uint8(4)


class Particles:
    """A set of N spheres in 3-D.

    Parameters
    ----------
    positions : (N, 3) array, m
    radii : (N,) array, m, all > 0
    density : float or (N,) array, kg/m^3 (used when ``masses`` is not given)
    velocities, spins : (N, 3) arrays, m/s and rad/s (default zero)
    flags : (N,) uint8 bit field of FIXED, SPIN_LOCKED, DRIVEN
    length_scales : float or (N,) array, optional
        Each grain's factor on the contact law's grain-size lengths (default 1): a graded
        sample's grain drawn S_i / S times larger than the law's upscaling S carries
        S_i / S. Only a law with ``reads_length_scale`` (the soft rock's) honours it.

    Arrays are public and may be modified in place between steps. The order of particles
    can change when the simulation reorders them for memory locality; ``ids`` keeps each
    particle's original index.
    """

    def __init__(
        self,
        positions,
        radii,
        density=2650.0,
        masses=None,
        velocities=None,
        spins=None,
        flags=None,
        length_scales=1.0,
    ):
        x = finite_array("Particles", "positions", positions, (3,))
        n = x.shape[0]
        if n == 0:
            raise InputError("Particles: 'positions' is empty; give at least one particle.")
        r = finite_array(
            "Particles", "radii", np.broadcast_to(np.asarray(radii, dtype=np.float64), (n,))
        )
        bad = np.flatnonzero(r <= 0)
        if bad.size:
            raise InputError(
                f"Particles: 'radii' must be > 0; particle {bad[0]} has radius {r[bad[0]]:g} m "
                f"({bad.size} bad in all). Give positive radii in metres."
            )
        self.x = x.copy()
        self.r = r.copy()
        self.v = (
            np.zeros((n, 3))
            if velocities is None
            else finite_array("Particles", "velocities", velocities, (3,)).copy()
        )
        self.w = (
            np.zeros((n, 3))
            if spins is None
            else finite_array("Particles", "spins", spins, (3,)).copy()
        )
        if masses is None:
            rho = finite_array(
                "Particles", "density", np.broadcast_to(np.asarray(density, dtype=np.float64), (n,))
            )
            if (rho <= 0).any():
                raise InputError("Particles: 'density' must be > 0 kg/m^3.")
            m = rho * (4.0 / 3.0) * np.pi * self.r**3
        else:
            m = finite_array(
                "Particles", "masses", np.broadcast_to(np.asarray(masses, dtype=np.float64), (n,))
            ).copy()
            if (m <= 0).any():
                raise InputError("Particles: 'masses' must be > 0 kg.")
        self.m = m
        self.inertia = 0.4 * m * self.r**2  # solid sphere
        self.flags = (
            np.zeros(n, np.uint8)
            if flags is None
            else np.ascontiguousarray(flags, dtype=np.uint8).copy()
        )
        if self.flags.shape != (n,):
            raise InputError(f"Particles: 'flags' must have shape ({n},), got {self.flags.shape}.")
        ls = finite_array(
            "Particles",
            "length_scales",
            np.broadcast_to(np.asarray(length_scales, dtype=np.float64), (n,)),
        )
        if (ls <= 0).any():
            raise InputError("Particles: 'length_scales' must be > 0 (1 for an ungraded grain).")
        self.length_scale = ls.copy()
        self.f = np.zeros((n, 3))  # total force of the last step, N
        self.t = np.zeros((n, 3))  # total torque of the last step, N m
        self.ncontact = np.zeros(n, np.int32)
        self.ids = np.arange(n, dtype=np.int64)
        # DEM share of mass and contacts (1 - w in a bridging shell, else 1)
        self.share = np.ones(n)
        # applied external force, N (kept between steps; its work is in the ledger)
        self.f_ext = np.zeros((n, 3))

    # Every per-particle array, so that permute() cannot forget one.
    FIELDS = (
        "x",
        "r",
        "v",
        "w",
        "m",
        "inertia",
        "flags",
        "f",
        "t",
        "ncontact",
        "ids",
        "share",
        "f_ext",
        "length_scale",
    )

    def __len__(self):
        return self.x.shape[0]

    @property
    def n(self):
        return self.x.shape[0]

    def inv_mass(self):
        """1/m, zero for fixed or driven particles (infinite mass for contacts), 1/kg."""
        inv = 1.0 / self.m
        inv[(self.flags & (FIXED | DRIVEN)) != 0] = 0.0
        return inv

    def inv_inertia(self):
        """1/I, zero where the spin is locked, fixed or driven, 1/(kg m^2)."""
        inv = 1.0 / self.inertia
        inv[(self.flags & (FIXED | DRIVEN | SPIN_LOCKED)) != 0] = 0.0
        return inv

    def permute(self, order):
        """Reorder all per-particle arrays so that new index k holds old particle order[k]."""
        for name in self.FIELDS:
            setattr(self, name, np.ascontiguousarray(getattr(self, name)[order]))

    def index_of(self, ids):
        """Current indices of the particles whose original ids are given."""
        inv = np.empty_like(self.ids)
        inv[self.ids] = np.arange(self.n)
        return inv[np.asarray(ids)]

    def volume(self):
        """Total solid volume, m^3."""
        return float((4.0 / 3.0) * np.pi * np.sum(self.r**3))
