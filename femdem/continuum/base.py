"""The interface the coupling uses to talk to a continuum, and nothing else."""

import time
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np
from mpi4py import MPI
from numba import njit

from ..errors import InputError

# relaxations test their unbalanced-force ratio every this many steps
CHECK_EVERY = 50


@njit(cache=True)
def gather_nodes(indptr, nodes, weights, nodal, out):
    """out[r] = sum over row r's entries of weight * nodal[node] (G applied)."""
    for r in range(indptr.size - 1):
        for a in range(out.shape[1]):
            s = 0.0
            for k in range(indptr[r], indptr[r + 1]):
                s += weights[k] * nodal[nodes[k], a]
            out[r, a] = s


@njit(cache=True)
def scatter_nodes(indptr, nodes, weights, values, out):
    """out[node] += weight * values[r] over every entry (G^T applied); serial: nodes repeat."""
    for r in range(indptr.size - 1):
        for k in range(indptr[r], indptr[r + 1]):
            for a in range(out.shape[1]):
                out[nodes[k], a] += weights[k] * values[r, a]


class Route:
    """The way between this rank's points and the ranks that hold them: ``dest`` gives the
    holding rank of each point. ``forward`` sends per-point values to the holders, where they
    arrive as rows grouped by source rank, each source's points in its order; ``backward``
    returns per-row values to the points that asked. Both are collective over ``comm``."""

    def __init__(self, comm, dest):
        dest = np.asarray(dest, np.int64).ravel()
        self.comm = comm
        self.n_points = dest.size
        self.order = np.argsort(dest, kind="stable")
        self.send = np.bincount(dest, minlength=comm.size).astype(np.int64)
        self.recv = (
            np.asarray(comm.alltoall(self.send.tolist()), np.int64)
            if comm.size > 1
            else self.send.copy()
        )
        self.n_rows = int(self.recv.sum())
        self.source = np.repeat(np.arange(comm.size), self.recv)  # the asking rank of each row
        # (every point stays, in its order: the stable sort of one rank)
        self._identity = comm.size == 1

    # wall seconds spent in the exchanges of every route (a coupling books them as its exchange)
    seconds = 0.0

    def _exchange(self, values, sent, got, n_out, width):
        """``values`` grouped by destination (``sent`` rows to each rank) for ``got`` rows from
        each."""
        if self.comm.size == 1:
            return values.copy()
        t0 = time.perf_counter()
        out = np.empty((n_out, width))
        self.comm.Alltoallv(
            [values, (sent * width, _starts(sent) * width), MPI.DOUBLE],
            [out, (got * width, _starts(got) * width), MPI.DOUBLE],
        )
        Route.seconds += time.perf_counter() - t0
        return out

    def forward(self, values, width=3):
        """Per-point values ((n_points, width), or (n_points,) for width 1) to the holders:
        (n_rows, width) on each rank."""
        v = np.asarray(values, np.float64).reshape(self.n_points, width)
        v = np.ascontiguousarray(v if self._identity else v[self.order])
        return self._exchange(v, self.send, self.recv, self.n_rows, width)

    def backward(self, rows, width=3):
        """Per-row values ((n_rows, width)) back to the points that asked: (n_points, width)."""
        r = np.ascontiguousarray(np.asarray(rows, np.float64).reshape(self.n_rows, width))
        got = self._exchange(r, self.recv, self.send, self.n_points, width)
        if self._identity:
            return got
        out = np.empty_like(got)
        out[self.order] = got
        return out


def _starts(counts):
    return np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)


@dataclass
class Embedding:
    """Points located in a continuum: each rank's own points (``route.n_points`` of them, the
    ones it passed to ``locate``) and, on the ranks holding their cells, the interpolation
    operator G, stored sparse (CSR) over rows.

    Row r is the r-th point that ``route`` brings to this rank; ``nodes`` are this rank's
    local node (block) indices and ``weights`` the shape-function values there. Every point
    is held by exactly one rank, so what the rows give goes back to the one rank that asked.
    ``cells`` are the rows' cells (zones); ``reused``: this embedding kept the cells of the
    one it was located from; ``reference``: the rows' reference-cell coordinates (to tell
    whether a point left its cell; a back-end may leave it None); ``unique_nodes`` and
    ``local_index``: the nodes the rows touch once each and every entry's place among them
    (filled by a back-end that needs them, None until then).
    """

    route: Route
    indptr: np.ndarray
    nodes: np.ndarray
    weights: np.ndarray
    cells: np.ndarray
    reused: bool = False
    reference: np.ndarray | None = None
    unique_nodes: np.ndarray | None = field(default=None, repr=False)
    local_index: np.ndarray | None = field(default=None, repr=False)

    @property
    def n_points(self):
        """This rank's points (the ones it asked for)."""
        return self.route.n_points

    @property
    def n_rows(self):
        """The points whose cells this rank holds."""
        return self.indptr.size - 1

    def apply(self, nodal):
        """G @ nodal on this rank's rows: (n_rows, k) from nodal (n_nodes, k)."""
        out = np.empty((self.n_rows, nodal.shape[1]))
        gather_nodes(
            self.indptr,
            self.nodes,
            self.weights,
            np.ascontiguousarray(nodal, dtype=np.float64),
            out,
        )
        return out

    def apply_transpose(self, values, n_nodes):
        """G^T @ values: nodal (n_nodes, k) from values on this rank's rows (n_rows, k)."""
        values = np.ascontiguousarray(values, dtype=np.float64)
        out = np.zeros((n_nodes, values.shape[1]))
        scatter_nodes(self.indptr, self.nodes, self.weights, values, out)
        return out

    def to_rows(self, values):
        """Values at this rank's points ((n_points, 3)) to the rows that hold them (collective)."""
        return self.route.forward(values)

    def to_points(self, rows):
        """Values on this rank's rows back to the points that asked ((n_points, 3), collective)."""
        return self.route.backward(rows)


@dataclass(frozen=True)
class CompiledStep:
    """A continuum's coupled step in compiled code, for a caller that runs many in its own
    compiled loop: ``kernel(args, kick, dt, u_at, v_at, acc)`` takes the point forces ``kick``
    (N, (n_points, 3)) at an embedding's points in place of the last ones, advances one step of
    ``dt`` (s) and writes the displacement and velocity there into ``u_at`` and ``v_at``;
    ``acc`` holds the running sums the continuum books, and ``finish()`` hands them back to
    it after the loop."""

    kernel: object
    args: tuple
    acc: np.ndarray
    finish: object

    @classmethod
    def booking(cls, owner, names, kernel, args):
        """The step whose ``acc`` starts from ``owner``'s attributes ``names`` (its running
        sums, in the kernel's order) and whose ``finish`` writes them back."""
        acc = np.array([float(getattr(owner, n)) for n in names])

        def finish():
            for n, a in zip(names, acc):
                setattr(owner, n, float(a))

        return cls(kernel, args, acc, finish)


@dataclass(frozen=True)
class Solved:
    """What a static solve or a relaxation did. ``steps``: CG iterations (0 for a direct
    solve) or explicit relaxation steps; ``ratio``: FLAC's unbalanced-force ratio after it,
    the largest unbalanced force on a free dof over the largest internal one (the same
    measure on every back-end); ``method``: "lu", "cg" or "relaxation"."""

    steps: int
    ratio: float
    method: str


def outside_error(comm, points, missing):
    """The error for points that no cell of the mesh contains, the same on every rank of
    ``comm`` (collective; None when no rank has such points): ``missing`` are the indices
    of this rank's ``points`` that lie outside."""
    idx = np.asarray(missing, np.int64)
    mine = [(comm.rank, int(i), np.round(points[i], 6).tolist()) for i in idx[:5]]
    parts = comm.allgather((int(idx.size), mine)) if comm.size > 1 else [(int(idx.size), mine)]
    total = sum(n for n, _ in parts)
    if total == 0:
        return None
    named = [
        f"{i}: {x}" if comm.size == 1 else f"{i} of rank {r}: {x}"
        for _, some in parts
        for r, i, x in some
    ][:5]
    return InputError(
        f"locate: {total} point(s) lie outside the continuum mesh "
        f"({', '.join(named)}{' ...' if total > 5 else ''}); "
        "move them inside or enlarge the mesh."
    )


class Continuum(ABC):
    """An elastic continuum that the coupling can drive. All methods are collective over ``comm``.

    Units: m, N, Pa, kg, s. ``w`` (set_weight) scales stiffness and mass, in [0, 1].
    Attributes every back-end sets: ``comm`` (the communicator its calls are collective
    over) and ``mode`` ("static": ``solve()``; "dynamic": ``advance(dt)``).
    """

    comm = None
    mode = None

    @abstractmethod
    def set_weight(self, w):
        """Scale stiffness and mass by w in [0, 1] (a number, or a callable on (3, n) points
        giving one value per zone or cell); a value outside [0, 1] is refused (InputError)."""

    @abstractmethod
    def relax(self, tol=1e-7, max_steps=None):
        """The static state for the current loads by damped explicit stepping (a continuum
        brought to rest) until the unbalanced-force ratio is below ``tol``, in at most
        ``max_steps`` steps (None: the back-end's default); RuntimeError if not reached.
        Returns a ``Solved``."""

    @abstractmethod
    def set_fields(self, u=None, v=None):
        """Nodal displacement (m) and velocity (m/s) from functions of points x ((3, n), m)
        returning (3, n) (an initial state; a field left None is kept)."""

    @abstractmethod
    def write(self, path):
        """The displacement field (and what else the back-end holds) to ``path`` for ParaView."""

    def compiled_step(self, emb):
        """The coupled step at ``emb``'s points in compiled code (a ``CompiledStep``), the same
        numbers as clear_point_forces, add_point_forces, advance, displacement_at and
        velocity_at; optional: None when a back-end (or this configuration) has none."""
        return None

    def mobility_diagonal(self, emb, dt):
        """The diagonal of ``mobility`` at this rank's points ((n, 3)), for the tie's
        preconditioner; optional: None when a back-end does not provide it."""
        return None

    def raise_mass(self, emb, k, omega):
        """Selective mass scaling for point springs: springs of stiffness k (N/m, (n,) at this
        rank's embedded points) lumped to the nodes, kappa_j = sum_i N_j(x_i) k_i, and every
        node's lumped mass m_j raised to kappa_j / omega^2 where it is lighter, so that
        Gershgorin's bound on the springs' frequency over the masses, max sqrt(kappa_j / m_j),
        is at most ``omega`` (1/s). Held dofs are left as they are. The stable step can only
        grow. Collective. Returns (added, loaded): the mass added and the mass the loaded nodes
        had before, kg, summed over the ranks. Optional: InputError when a back-end has none."""
        raise InputError(f"{type(self).__name__} has no selective mass scaling (raise_mass).")

    @abstractmethod
    def locate(self, points, previous=None, pad=0.0):
        """Embedding of this rank's points (n, 3; each rank passes its own, n may differ and be
        0; a point two ranks pass is two points). The ranks holding their cells keep the
        interpolation; the values below come back to the rank that passed the point. With
        ``previous`` (the embedding of the same points earlier, each rank's in the same
        order), cells are kept while every point is still inside its cell and only the
        weights are updated; otherwise a full search. A point outside the mesh by at most
        ``pad`` (m) is embedded in the nearest cell, the field extrapolated linearly from it.
        Raises InputError on every rank naming the points that lie outside."""

    @abstractmethod
    def displacement_at(self, emb):
        """Displacement (n, 3) at this rank's embedded points."""

    @abstractmethod
    def velocity_at(self, emb):
        """Velocity (n, 3) at this rank's embedded points."""

    @abstractmethod
    def add_point_forces(self, emb, f):
        """Add G^T f to the nodal loads (f: (n, 3) N at this rank's points; the loads of all
        ranks' points add up)."""

    @abstractmethod
    def clear_point_forces(self):
        """Remove the point loads added so far."""

    @abstractmethod
    def solve(self, tol=None, max_steps=None):
        """Quasi-static: the equilibrium displacement for the current loads, to an
        unbalanced-force ratio ``tol`` in at most ``max_steps`` iterations or steps (None:
        what the back-end was built with; a direct solve needs neither). RuntimeError if not
        reached. Returns a ``Solved``."""

    @abstractmethod
    def advance(self, dt, tie=None):
        """Dynamic: one explicit central-difference step of dt (s). ``tie = (emb, fn)``: before
        the update, ``fn`` is given the trial velocity at this rank's embedded points (the
        velocity this step makes without the tie, (n, 3)) and returns point forces (n, 3) N
        there that act during this step only; their work is booked as external. ``fn`` is
        called on every rank (it may call collectives)."""

    @abstractmethod
    def mobility(self, emb, f, dt):
        """The velocity change (m/s, (n, 3)) at this rank's embedded points that the point
        forces of all ranks (f: N, (n, 3) at this rank's points) acting for one step dt make:
        G (M + dt C)^-1 G^T f dt, with the held dofs fixed. Linear, symmetric, positive
        semi-definite in f (over all ranks' points together)."""

    @abstractmethod
    def stable_dt(self):
        """Largest stable explicit step, s."""

    @abstractmethod
    def energy(self):
        """dict of kinetic, strain, external work, damping dissipation (J)."""

    @abstractmethod
    def state(self):
        """The fields and running sums that a restart needs (displacement, velocity, energy
        books; not the point loads, which the coupling sets anew every step), as a dict of numpy
        arrays and floats on rank 0 (None on the other ranks), as a versioned record
        (femdem.io.records). Keyed so that ``set_state`` can read it back on a continuum built
        the same way, on any number of ranks."""

    @abstractmethod
    def set_state(self, state):
        """Put back what ``state()`` returned (given on rank 0; the others may pass None)."""
