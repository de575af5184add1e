"""The DEM side of a coupling, as one small object: the shell grains of a Simulation by id and
the few things a handshake does with them. The coupling reaches the DEM only through this
port (as Kratos' solvers exchange data through interfaces, never each other's arrays), so a
DEM split over ranks changes the port, not the handshakes.

Units: m, m/s, N, kg, J. Forces are the contact forces on the shell grains (what the rest of
the DEM exerts on them), without gravity and applied loads.
"""

import numpy as np

from ..dem.particles import DRIVEN, FIXED


class DEMPort:
    """Shell grains of ``sim`` (a femdem.dem.Simulation), attached by ``attach(rows)``."""

    def __init__(self, sim):
        self.sim = sim
        self.ids = np.zeros(0, np.int64)
        self._index = np.zeros(0, np.int64)

    # ------------------------------------------------------------------ the scene
    @property
    def dt(self):
        """The DEM step, s."""
        return self.sim.dt

    @property
    def dt_stable(self):
        return self.sim.dt_stable

    def set_dt(self, dt):
        self.sim.set_dt(dt)

    def all_positions(self):
        """Every grain's centre (m, (n, 3), by current row)."""
        return self.sim.p.x.copy()

    def positions_by_id(self):
        """Every grain's centre (m, (n, 3)) in the order of the original ids."""
        p = self.sim.p
        return p.x[np.argsort(p.ids)].copy()

    def energy_balance(self):
        return self.sim.energy_balance()

    def step(self):
        """One DEM step."""
        self.sim.step()

    # ------------------------------------------------------------------ the shell
    def attach(self, rows):
        """Take the grains at ``rows`` (current row indices) as the shell."""
        self._index = np.asarray(rows, np.int64).copy()
        self.ids = self.sim.p.ids[self._index].copy()

    def attach_ids(self, ids):
        """Take the grains of these original ids as the shell (a restart)."""
        self.ids = np.asarray(ids, np.int64).copy()
        self._index = self.sim.p.index_of(self.ids)

    def rows(self):
        """Current rows of the shell grains (the DEM reorders its arrays by cell)."""
        p = self.sim.p
        if not np.array_equal(p.ids[self._index], self.ids):
            self._index = p.index_of(self.ids)
        return self._index

    def any_held(self):
        """True when a shell grain is fixed or already driven."""
        return bool(np.any(self.sim.p.flags[self.rows()] & (DRIVEN | FIXED)))

    def masses(self):
        return self.sim.p.m[self.rows()].copy()

    def positions(self):
        return self.sim.p.x[self.rows()].copy()

    def velocities(self):
        return self.sim.p.v[self.rows()].copy()

    def contact_forces(self, masses):
        """Contact forces on the shell grains at the last step's start (N, (k, 3)); ``masses``
        are the shell's (scaled) masses whose weight is taken off."""
        p, rows = self.sim.p, self.rows()
        return p.f[rows] - masses[:, None] * self.sim.gravity - p.f_ext[rows]

    def set_shares(self, share):
        """Bridging: scale the shell's masses and contacts by ``share`` (1 - w). Returns what
        ``restore`` needs to undo it."""
        p, rows = self.sim.p, self.rows()
        old = (p.m.copy(), p.share.copy(), self.sim.dt)
        p.m[rows] *= share
        p.share[rows] = share
        self.sim.state_changed()
        return old

    def restore(self, old):
        p = self.sim.p
        p.m[:], p.share[:], self.sim.dt = old
        self.sim.state_changed()

    def drive(self):
        """Layer: the shell grains are moved from outside from now on (at rest, DRIVEN)."""
        p, rows = self.sim.p, self.rows()
        p.flags[rows] |= DRIVEN
        p.v[rows] = 0.0
        p.w[rows] = 0.0
        self.sim.state_changed()  # masses changed meaning: rebuild and restart the ledger

    def set_velocity(self, v):
        self.sim.p.v[self.rows()] = v

    def move_to(self, x, forces):
        """Move the driven shell to ``x`` now, booking in the DEM's ledger the work of that
        move against ``forces`` (N, the contact forces on the shell)."""
        p, rows = self.sim.p, self.rows()
        self.sim.add_driven_work(-float(np.sum(forces * (x - p.x[rows]))))
        p.x[rows] = x

    def constrain(self, dv, v_before):
        """Change the shell's velocities by ``dv`` after a step as a tie impulse would
        (Simulation.constrain books its work)."""
        self.sim.constrain(self.rows(), dv, v_before)

    def balance_initial_forces(self):
        """Bridging with a pre-stressed DEM: the net force that the shares (and the cut at the
        shell's outer edge) leave on shell grains and on the grains touching them becomes a
        constant applied load (an in-situ stress), so the coupled start is in equilibrium.
        Returns the number of grains so loaded."""
        sim = self.sim
        p = sim.p
        shell = self.rows()
        f = sim.contact_forces() + p.m[:, None] * sim.gravity + p.f_ext
        on = sim.touch.astype(bool)
        i = np.repeat(np.arange(p.n), np.diff(sim.row_start))[on]
        j = sim.nbr[on]
        in_s = np.zeros(p.n, bool)
        in_s[shell] = True
        rows = np.unique(np.concatenate([shell, j[in_s[i]], i[in_s[j]]]))
        rows = rows[(p.flags[rows] & (FIXED | DRIVEN)) == 0]
        p.f_ext[rows] -= f[rows]
        return int(rows.size)

    def shell_stiffness(self):
        """Sum over each shell grain's contacts (pairs within reach and walls) of the larger
        of the normal and tangential stiffness, N/m ((k,))."""
        sim = self.sim
        p = sim.p
        from ..dem import kernels as K
        g, v = sim._wall_geometry()
        # the stiffness-row kernel with unit inverse masses and no rotation gives 2 sum k
        rows = K.stiffness_rows(sim.law.pair_stiffness, sim.law.params, sim.wparams, sim.wkind, g, v, p.x, p.r,
                                np.ones(p.n), np.zeros(p.n), p.share, sim.row_start, sim.nbr,
                                sim.reach + sim.skin, sim.skin)
        return 0.5 * rows[self.rows()]

    def largest_free_force(self):
        """Largest net force on a grain that is not driven, N."""
        p = self.sim.p
        free = (p.flags & DRIVEN) == 0
        return float(np.abs(p.f[free]).max(initial=0.0))


class EmptyPort:
    """The DEM side on a rank that holds no grains (the DEM lives on rank 0): no shell
    grains, so its arrays are empty and its steps and changes do nothing; the scene's own
    values (step, ledger) come from rank 0's port."""

    ids = np.zeros(0, np.int64)

    def all_positions(self):
        return np.zeros((0, 3))

    def attach(self, rows):
        if len(rows):
            raise ValueError("EmptyPort: a rank without grains has no shell grains to attach")

    def attach_ids(self, ids):
        self.attach(ids)

    def step(self):
        pass

    def masses(self):
        return np.zeros(0)

    def positions(self):
        return np.zeros((0, 3))

    velocities = positions

    def contact_forces(self, masses):
        return np.zeros((0, 3))

    def shell_stiffness(self):
        return np.zeros(0)

    def set_shares(self, share):
        return None

    def restore(self, old):
        pass

    def drive(self):
        pass

    def set_velocity(self, v):
        pass

    def move_to(self, x, forces):
        pass

    def constrain(self, dv, v_before):
        pass

    def balance_initial_forces(self):
        return 0

    def set_dt(self, dt):
        pass
