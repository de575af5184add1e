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
    """Shell grains of ``sim`` (a femdem.dem.Simulation, or a DistributedSimulation: then
    each rank's port holds the shell grains that rank owns), attached by ``attach(rows)``.

    Each shell grain has a key, its place in the shell (0 .. n_shell - 1 over all ranks);
    the port keeps its grains in key order. ``carry(owner, names)``: per-shell arrays of
    ``owner`` (attributes in the port's order) that move with the grains when the DEM
    reorders its rows or hands grains to other ranks; ``moved`` is set when this rank's
    shell changed so (the coupling then locates it again)."""

    def __init__(self, sim):
        self.sim = sim
        self.spread = sim.domain.spread  # a DistributedSimulation: every rank holds a part
        self.ids = np.zeros(0, np.int64)
        self.keys = np.zeros(0, np.int64)
        self._index = np.zeros(0, np.int64)
        self._carried = (None, ())
        self.moved = False

    def detach(self):
        """Stop following the DEM's reordering (a port replaced by another)."""
        if self in self.sim.carriers:
            self.sim.carriers.remove(self)

    # ------------------------------------------------------------------ the scene
    @property
    def dt(self):
        """The DEM step, s."""
        return self.sim.dt

    @property
    def dt_stable(self):
        return self.sim.dt_stable

    @property
    def allows_unstable_dt(self):
        """Whether the DEM was built to step above its stable step (allow_unstable_dt: its
        blow-up check then stops the run)."""
        return self.sim.allow_unstable

    def set_dt(self, dt):
        self.sim.set_dt(dt)

    def _n(self):
        return self.sim.domain.owned_rows()

    def all_positions(self):
        """The centres of the grains this rank owns (m, (n, 3), by current row)."""
        return self.sim.p.x[: self._n()].copy()

    def positions_by_id(self):
        """Every grain's centre (m, (n, 3)) in the order of the original ids (collective
        when spread)."""
        if self.spread:
            return self.sim.gathered("x")
        p = self.sim.p
        return p.x[np.argsort(p.ids)].copy()

    def energy_balance(self):
        return self.sim.energy_balance()

    def step(self):
        """One DEM step."""
        self.sim.step()

    def run(self, steps):
        """``steps`` DEM steps (in compiled code, as Simulation.run takes them)."""
        self.sim.run(steps)

    # ------------------------------------------------------------------ the shell
    def attach(self, rows, first_key=0):
        """Take the owned grains at ``rows`` (current row indices) as the shell, with keys
        ``first_key``, ``first_key + 1``, ... in that order."""
        self._index = np.asarray(rows, np.int64).copy()
        self.ids = self.sim.p.ids[self._index].copy()
        self.keys = first_key + np.arange(self._index.size, dtype=np.int64)

    def attach_ids(self, ids, keys=None):
        """Take the grains of these original ids as the shell (a restart), with these keys
        (None: 0, 1, ... in the order given)."""
        self.ids = np.asarray(ids, np.int64).copy()
        rows = self.sim.domain.rows_of_ids(self.ids)
        if np.any((rows < 0) | (rows >= self._n())):
            raise ValueError(
                "DEMPort.attach_ids: some shell grains are not among this rank's grains"
            )
        self._index = rows
        self.keys = (
            np.arange(self.ids.size, dtype=np.int64)
            if keys is None
            else np.asarray(keys, np.int64).copy()
        )

    def carry(self, owner, names):
        """Move ``owner``'s per-shell arrays ``names`` (None allowed) with the shell grains
        (the port becomes one of the DEM's carriers until ``detach``)."""
        self._carried = (owner, tuple(names))
        if self not in self.sim.carriers:
            self.sim.carriers.append(self)

    def fields(self):
        """(The DEM's carrier call) this rank's shell as per-row arrays over the owned rows:
        the key (-1 off the shell) and the carried arrays."""
        n = self._n()
        key = np.full(n, -1.0)
        key[self._index] = self.keys
        out = {"key": key}
        owner, names = self._carried
        for name in names:
            v = getattr(owner, name)
            if v is None:
                continue
            a = np.zeros((n,) + v.shape[1:])
            a[self._index] = v
            out[name] = a
        return out

    def take(self, fields):
        """(The DEM's carrier call) the shell back from per-row arrays over the new owned
        rows: the rows with a key, in key order; the carried arrays set on their owner."""
        key = fields["key"]
        rows = np.flatnonzero(key >= 0)
        rows = rows[np.argsort(key[rows], kind="stable")]
        keys = key[rows].astype(np.int64)
        self.moved = self.moved or not np.array_equal(keys, self.keys)
        self._index, self.keys = rows, keys
        self.ids = self.sim.p.ids[rows].copy()
        owner, names = self._carried
        for name in names:
            if name in fields:
                setattr(owner, name, np.ascontiguousarray(fields[name][rows]))

    def rows(self):
        """Current rows of the shell grains (the DEM reorders its arrays by cell)."""
        return self._index

    def any_held(self):
        """True when a shell grain of this rank is fixed or already driven."""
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
        ``restore`` needs to undo it. Collective when spread."""
        p, rows = self.sim.p, self.rows()
        old = (p.m.copy(), p.share.copy(), self.sim.dt)
        p.m[rows] *= share
        p.share[rows] = share
        self.sim.state_changed()
        return old

    def restore(self, old):
        p = self.sim.p
        if self.spread:  # (the shares' rebuild may have moved grains between ranks: undo by row)
            rows = self.rows()
            p.m[rows] /= p.share[rows]
            p.share[rows] = 1.0
            self.sim.dt = old[2]
        else:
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
        self.sim.grains_moved()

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
        Returns the number of this rank's grains so loaded (collective when spread)."""
        sim = self.sim
        p, n = sim.p, self._n()
        shell = self.rows()
        f = sim.contact_forces()[:n] + p.m[:n, None] * sim.gravity + p.f_ext[:n]
        on = sim.touch.astype(bool)
        i = np.repeat(np.arange(p.n), np.diff(sim.row_start))[on]
        j = sim.nbr[on]
        in_s = np.zeros(n)
        in_s[shell] = 1.0
        in_s = sim.domain.to_ghosts(in_s) > 0  # (a ghost is in the shell when its owner says so)
        rows = np.unique(np.concatenate([shell, j[in_s[i]], i[in_s[j]]]))
        rows = rows[rows < n]  # (each rank loads its own grains)
        rows = rows[(p.flags[rows] & (FIXED | DRIVEN)) == 0]
        p.f_ext[rows] -= f[rows]
        return int(rows.size)

    def shell_stiffness(self):
        """Sum over each shell grain's contacts (pairs within reach and walls) of the larger
        of the normal and tangential stiffness, N/m ((k,)). Collective when spread."""
        p = self.sim.p
        # the stiffness rows with unit inverse masses and no rotation give 2 sum k
        return 0.5 * self.sim.stiffness_rows(np.ones(p.n), np.zeros(p.n))[self.rows()]

    def largest_free_force(self):
        """Largest net force on a grain of this rank that is not driven, N."""
        p, n = self.sim.p, self._n()
        free = (p.flags[:n] & DRIVEN) == 0
        return float(np.abs(p.f[:n][free]).max(initial=0.0))


class EmptyPort:
    """The DEM side on a rank that holds no grains (the DEM lives on rank 0): no shell
    grains, so its arrays are empty and its steps and changes do nothing; the scene's own
    values (step, ledger) come from rank 0's port."""

    ids = keys = np.zeros(0, np.int64)
    spread, moved = False, False

    def carry(self, owner, names):
        pass

    def detach(self):
        pass

    def all_positions(self):
        return np.zeros((0, 3))

    def attach(self, rows, first_key=0):
        if len(rows):
            raise ValueError("EmptyPort: a rank without grains has no shell grains to attach")

    def attach_ids(self, ids, keys=None):
        self.attach(ids)

    def step(self):
        pass

    def run(self, steps):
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
