"""Where a scene's grains live, as the one API that laws' books, coupling ports and the
problems use to reach its rows: ``SerialDomain`` when one process holds the whole scene,
``SlabDomain`` for one rank's slab of a scene spread over MPI (``femdem.dem.distributed``,
with the slabs and the ghost shell of ``femdem.dem.slabs``). A scene hands out its own as
``sim.domain``; code written against it runs unchanged on one rank and spread.
"""

import weakref

import numpy as np


class SerialDomain:
    """Where a scene's grains live when one process holds them all: every row is owned, a sum
    over ranks is the value itself, and nothing travels. Laws' books, coupling ports and the
    problems reach a scene's rows only through this API (``Simulation.domain``), so the same
    code runs on a whole scene and on one rank's slab (``SlabDomain``).

    Parameters
    ----------
    sim : femdem.dem.Simulation
        The scene whose rows this describes.
    """

    spread = False  # True where each rank holds a slab of the scene

    def __init__(self, sim):
        # a weak reference, as a law's state keeps: a strong one would make every scene a
        # reference cycle, kept in memory until the cyclic collector happens to run
        self._sim = weakref.ref(sim)

    @property
    def sim(self):
        return self._sim()

    def owned_rows(self):
        """How many particles (the first rows) this rank owns and steps."""
        return self.sim.p.n

    def scene_size(self):
        """Number of grains in the whole scene (over every rank)."""
        return self.sim.p.n

    def from_root(self, value):
        """``value`` as rank 0 gave it (collective where spread)."""
        return value

    def rows_of_ids(self, ids):
        """Rows of the grains of original ``ids`` (any shape, ids in 0..n-1); -1 where a grain
        is not among this rank's rows (owned or ghost)."""
        return self.sim.p.index_of(ids)

    def to_owners(self, per_row):
        """A count or sum per row (owned rows, then ghosts) as totals on the owned rows, each
        ghost's value added into its owner's (the halo's reverse direction; collective)."""
        return per_row

    def to_ghosts(self, owned):
        """A per-grain array of the owned rows extended over every row, ghosts taking their
        owners' values (the halo's forward direction; collective)."""
        return owned

    def sum(self, value):
        """``value`` (a number or an array) summed over the ranks (collective)."""
        return value

    def max(self, value):
        """The largest of the ranks' ``value`` (a number; collective)."""
        return value

    def concat(self, a):
        """The arrays ``a`` of every rank joined along their first axis (collective)."""
        return a

    def gather_events(self, items):
        """The event tuples ``items`` (step, id, id, ...) of every rank joined, sorted by step
        and pair where there is more than one rank (collective)."""
        return list(items)


class SlabDomain(SerialDomain):
    """One rank's slab of a scene spread by ``Slabs`` (``femdem.dem.distributed``): the owned
    rows come first, then the ghosts from the rank above, whose values travel through the
    scene's ``Halo``. Every method that moves values is collective.

    Parameters
    ----------
    sim : femdem.dem.distributed.DistributedSimulation
        The rank's part of the scene (its ``comm``, ``halo``, ``n_own`` and ``n_total``).
    """

    spread = True

    def owned_rows(self):
        return self.sim.n_own  # (a ghost's owner lists it on its walls and books its bonds)

    def scene_size(self):
        return self.sim.n_total

    def from_root(self, value):
        comm = self.sim.comm
        return comm.bcast(value if comm.rank == 0 else None, root=0)

    def rows_of_ids(self, ids):
        ids = np.asarray(ids, np.int64)
        have_ids = self.sim.p.ids
        order = np.argsort(have_ids)
        have = have_ids[order]  # (a grain is here once: owned, or a ghost from above)
        if have.size == 0:
            return np.full(ids.shape, -1, np.int64)
        at = np.minimum(np.searchsorted(have, ids), have.size - 1)
        return np.where(have[at] == ids, order[at], -1)

    def to_owners(self, per_row):
        n = self.sim.n_own
        per_row = np.asarray(per_row)
        out = np.array(per_row[:n])
        ghosts = per_row[n:]
        width = int(np.prod(per_row.shape[1:]))
        back = self.sim.halo.back(
            np.ascontiguousarray(ghosts, np.float64).reshape(ghosts.shape[0], width)
        )
        # (counts below 2**53 are exact)
        out[self.sim.halo.sent] += back.reshape((-1,) + per_row.shape[1:]).astype(out.dtype)
        return out

    def to_ghosts(self, owned):
        n = self.sim.n_own
        return np.concatenate([owned[:n], self.sim.halo.forward(np.ascontiguousarray(owned[:n]))])

    def sum(self, value):
        comm = self.sim.comm
        if isinstance(value, np.ndarray):
            out = np.empty_like(value)
            from mpi4py import MPI  # (not at the top: a serial scene never loads MPI)

            comm.Allreduce(np.ascontiguousarray(value), out, op=MPI.SUM)
            return out
        return comm.allreduce(value)

    def max(self, value):
        from mpi4py import MPI

        return self.sim.comm.allreduce(value, op=MPI.MAX)

    def concat(self, a):
        return np.concatenate(self.sim.comm.allgather(np.asarray(a)))

    def gather_events(self, items):
        joined = [e for part in self.sim.comm.allgather(list(items)) for e in part]
        return sorted(joined, key=lambda e: (e[0], min(e[1], e[2]), max(e[1], e[2])))
