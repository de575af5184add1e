"""Spatial decomposition of the grains over MPI ranks: slabs along one axis, migration of grains
with their pair histories, and the ghost shell each rank needs from its neighbours.

Rank k owns the grains with ``cuts[k] <= x[axis] < cuts[k + 1]`` (the outer cuts are -inf and
+inf). A grain is known everywhere by its id (an int64 that stays with it), a pair by its two
ids, smaller first, so histories survive moving between ranks and reordering within one.
A pair across a cut is computed once, by the lower rank, which hands the upper grain's side back
(LAMMPS' "newton on" over a half shell): a rank's ghosts are the grains of the rank above it
within the ghost width of their shared cut, so a slab must be at least that thick (``Slabs.check``).
"""

import numpy as np
from mpi4py import MPI

from ..errors import InputError


class Slabs:
    """Slabs along ``axis`` (0, 1, 2): rank k of ``comm`` owns ``cuts[k] <= x[axis] < cuts[k+1]``,
    ``cuts`` (m) of length comm.size + 1 from -inf to +inf."""

    def __init__(self, comm, cuts, axis):
        cuts = np.asarray(cuts, float)
        if axis not in (0, 1, 2):
            raise InputError(f"Slabs: 'axis' must be 0, 1 or 2, got {axis!r}.")
        if (
            cuts.shape != (comm.size + 1,)
            or not (cuts[0] == -np.inf and cuts[-1] == np.inf)
            or np.any(np.diff(cuts) < 0)
        ):
            raise InputError(
                f"Slabs: 'cuts' must rise from -inf to +inf with {comm.size + 1} entries "
                f"(one slab per rank), got {cuts.tolist()}."
            )
        self.comm, self.cuts, self.axis = comm, cuts, int(axis)

    @classmethod
    def balanced(cls, comm, x_local, axis=None):
        """Slabs holding equal numbers of grains (within one), cut halfway between grains;
        ``axis`` None: the longest side of the grains' bounding box. Collective."""
        x_local = np.asarray(x_local, float).reshape(-1, 3)
        lo = x_local.min(axis=0) if len(x_local) else np.full(3, np.inf)
        hi = x_local.max(axis=0) if len(x_local) else np.full(3, -np.inf)
        comm.Allreduce(MPI.IN_PLACE, lo, op=MPI.MIN)
        comm.Allreduce(MPI.IN_PLACE, hi, op=MPI.MAX)
        if not np.all(np.isfinite(lo)):
            raise InputError("Slabs.balanced: no grains on any rank.")
        if axis is None:
            axis = int(np.argmax(hi - lo))
        s = np.sort(np.concatenate(comm.allgather(x_local[:, axis])))
        n, k = s.size, comm.size
        cuts = [-np.inf]
        for q in range(1, k):
            m = (q * n) // k
            cuts.append(0.5 * (s[m - 1] + s[m]) if 0 < m < n else (s[-1] if m >= n else s[0]))
        cuts.append(np.inf)
        return cls(comm, cuts, axis)

    def __getstate__(self):
        return {**self.__dict__, "comm": None}  # (the scene that holds it hands the new one in)

    def owner(self, x):
        """The rank owning each of the points ``x`` (n, 3)."""
        return np.searchsorted(
            self.cuts[1:-1], np.asarray(x, float).reshape(-1, 3)[:, self.axis], side="right"
        )

    def check(self, width):
        """Refuse slabs thinner than the ghost ``width`` (m): a ghost would then be needed from
        beyond the neighbouring rank."""
        inner = np.diff(self.cuts[1:-1])
        if inner.size and inner.min() < width:
            k = int(np.argmin(inner)) + 1
            raise InputError(
                f"Slabs: rank {k}'s slab is {inner.min():.4g} m thick along axis {self.axis}, "
                "thinner "
                f"than the ghost width {width:.4g} m (reach + skin + largest diameter); run on "
                "fewer "
                f"ranks (at most about {int((self.cuts[-2] - self.cuts[1]) / width) + 2} for this "
                "scene)."
            )


def pair_keys(ids, i, j):
    """The ids of the pairs of rows ``i``, ``j`` as (m, 2) int64, smaller id first."""
    a, b = ids[i], ids[j]
    return np.stack([np.minimum(a, b), np.maximum(a, b)], axis=1).astype(np.int64)


def _exchange(comm, dest, payload):
    """Send row subsets of the arrays in ``payload`` (a tuple) to the ranks in ``dest`` (one
    per row); rows staying here are not sent. Returns the received tuples, this rank's own
    rows in its place."""
    order = np.argsort(dest, kind="stable")
    edges = np.searchsorted(dest[order], np.arange(comm.size + 1))
    rows = [order[edges[k] : edges[k + 1]] for k in range(comm.size)]
    got = comm.alltoall(
        [None if k == comm.rank else tuple(a[rows[k]] for a in payload) for k in range(comm.size)]
    )
    got[comm.rank] = tuple(a[rows[comm.rank]] for a in payload)
    return got


def migrate(slabs, ids, fields, keys=None, values=None, pair_dest=None):
    """Send each grain to the rank that owns it (``slabs.owner``), with its per-grain
    ``fields`` (dict of arrays, first axis the grain), and each pair history row (``keys``
    (m, 2) grain ids, ``values`` (m, ...)) to the lower of the ranks that own its two grains
    after the move (the rank that computes it; ``pair_dest``, one rank per pair, when the
    caller knows it, else found from every rank's grains). Returns (ids, fields, keys,
    values), grains ordered by id, pairs by key. Collective."""
    comm = slabs.comm
    ids = np.asarray(ids, np.int64)
    names = list(fields)
    got = _exchange(comm, slabs.owner(fields["x"]), (ids, *(fields[k] for k in names)))
    new_ids = np.concatenate([g[0] for g in got])
    order = np.argsort(new_ids, kind="stable")
    new_ids = new_ids[order]
    new_fields = {k: np.concatenate([g[1 + q] for g in got])[order] for q, k in enumerate(names)}
    if keys is None:
        return new_ids, new_fields, None, None
    keys = np.asarray(keys, np.int64).reshape(-1, 2)
    values = np.asarray(values)
    if pair_dest is None:
        # where each grain lives now, for the grains in this rank's pairs
        every = comm.allgather(new_ids)
        where_ids = np.concatenate(every)
        where_rank = np.repeat(np.arange(comm.size), [a.size for a in every])
        order = np.argsort(where_ids)
        where_ids, where_rank = where_ids[order], where_rank[order]
        if keys.size and not np.all(np.isin(keys, where_ids)):
            raise ValueError("migrate: a pair names a grain no rank holds")
        pair_dest = (
            np.minimum(
                where_rank[np.searchsorted(where_ids, keys[:, 0])],
                where_rank[np.searchsorted(where_ids, keys[:, 1])],
            )
            if keys.size
            else np.zeros(0, np.int64)
        )
    got = _exchange(comm, np.asarray(pair_dest), (keys, values))
    all_keys = np.concatenate([g[0] for g in got]).reshape(-1, 2)
    all_vals = np.concatenate([g[1] for g in got]).reshape((-1,) + values.shape[1:])
    order = np.lexsort((all_keys[:, 1], all_keys[:, 0]))
    all_keys, all_vals = all_keys[order], all_vals[order]
    if len(all_keys) > 1 and np.any(np.all(all_keys[1:] == all_keys[:-1], axis=1)):
        raise ValueError("migrate: a pair was held by two ranks")
    return new_ids, new_fields, all_keys, all_vals


class Halo:
    """The ghost shell between a rank and the one below it, from the owned positions ``x_own``
    at a list rebuild: ``sent`` are the owned rows within ``width`` (m) above this rank's lower
    cut, which the lower rank holds as ghosts; ``n_ghosts`` the grains the upper rank sends
    here. ``forward(a)`` sends the ``sent`` rows of an owned per-grain array down and returns
    the ghosts' rows from above; ``back(b)`` sends the ghosts' rows of ``b`` up to their owner
    and returns the values the lower rank sent back for the ``sent`` rows. Collective, as is
    every call."""

    def __init__(self, slabs, x_own, width):
        slabs.check(width)
        self.comm = comm = slabs.comm
        k = comm.rank
        xa = np.asarray(x_own, float).reshape(-1, 3)[:, slabs.axis]
        self.lower = k - 1 if k > 0 else MPI.PROC_NULL
        self.upper = k + 1 if k < comm.size - 1 else MPI.PROC_NULL
        self.sent = np.flatnonzero(xa < slabs.cuts[k] + width) if k > 0 else np.zeros(0, np.int64)
        self.n_ghosts = int(
            self._shift(
                np.array([self.sent.size]), self.lower, self.upper, int(k < comm.size - 1)
            ).sum()
        )

    def __getstate__(self):
        return {**self.__dict__, "comm": None}  # (the scene that holds it hands the new one in)

    def _shift(self, send, dest, source, nrecv):
        recv = np.empty((nrecv,) + send.shape[1:], send.dtype)
        self.comm.Sendrecv(np.ascontiguousarray(send), dest=dest, recvbuf=recv, source=source)
        return recv

    def forward(self, a):
        """The ghosts' rows of the owned per-grain array ``a`` (first axis the grain)."""
        return self.down(np.asarray(a)[self.sent])

    def down(self, rows):
        """Send ``rows`` (the values of the ``sent`` grains, in their order) to the lower rank;
        returns the ghosts' values from the upper one."""
        return self._shift(rows, self.lower, self.upper, self.n_ghosts)

    def down_start(self, rows):
        """``down`` without waiting: the sending and receiving start now; ``down_finish`` of
        what this returns waits for them and gives the ghosts' values."""
        recv = np.empty((self.n_ghosts,) + rows.shape[1:], rows.dtype)
        send = np.array(rows)  # (a copy: the caller may refill its array before the send ends)
        return (
            [self.comm.Irecv(recv, source=self.upper), self.comm.Isend(send, dest=self.lower)],
            recv,
            send,
        )

    def down_finish(self, started):
        requests, recv, _ = started
        MPI.Request.Waitall(requests)
        return recv

    def back(self, b):
        """Send ``b`` (the ghosts' rows, in the order ``forward`` gave them) to their owner;
        returns what came back for the ``sent`` rows, in their order."""
        return self._shift(np.asarray(b), self.upper, self.lower, self.sent.size)

    def message_sizes(self, bytes_per_grain):
        """(messages, bytes) this rank sends per ``forward`` of ``bytes_per_grain`` per ghost."""
        down = self.lower != MPI.PROC_NULL
        return int(down), int(self.sent.size * bytes_per_grain) if down else 0
