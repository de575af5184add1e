"""The interface the coupling uses to talk to a continuum, and nothing else."""

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from ..errors import InputError

# relaxations test their unbalanced-force ratio every this many steps
CHECK_EVERY = 50


@njit(cache=True)
def _gather(indptr, nodes, weights, nodal, out):
    """out[r] = sum over row r's entries of weight * nodal[node] (G applied)."""
    for r in range(indptr.size - 1):
        for a in range(out.shape[1]):
            s = 0.0
            for k in range(indptr[r], indptr[r + 1]):
                s += weights[k] * nodal[nodes[k], a]
            out[r, a] = s


@njit(cache=True)
def _scatter(indptr, nodes, weights, values, out):
    """out[node] += weight * values[r] over every entry (G^T applied); serial: nodes repeat."""
    for r in range(indptr.size - 1):
        for k in range(indptr[r], indptr[r + 1]):
            for a in range(out.shape[1]):
                out[nodes[k], a] += weights[k] * values[r, a]


@dataclass
class Embedding:
    """Points located in a continuum: the interpolation operator G, stored sparse (CSR).

    ``owned`` are the indices (into the caller's point list) of the points this rank owns;
    row r of G belongs to point ``owned[r]``; ``nodes`` are this rank's local node (block)
    indices and ``weights`` the shape-function values there. Every point is owned by exactly
    one rank, so sums over ranks of per-rank results give each point once. ``cells`` are the
    owning cells (zones); ``reused``: this embedding kept the cells of the one it was located
    from; ``reference``: the points' reference-cell coordinates (to tell whether a point left
    its cell; a back-end may leave it None); ``unique_nodes`` and ``local_index``: the nodes
    the rows touch once each and every entry's place among them (filled by a back-end that
    needs them, None until then).
    """

    n_points: int
    owned: np.ndarray
    indptr: np.ndarray
    nodes: np.ndarray
    weights: np.ndarray
    cells: np.ndarray
    reused: bool = False
    reference: np.ndarray | None = None
    unique_nodes: np.ndarray | None = field(default=None, repr=False)
    local_index: np.ndarray | None = field(default=None, repr=False)

    def apply(self, nodal):
        """G @ nodal for this rank's points: (n_owned, k) from nodal (n_nodes, k)."""
        out = np.empty((self.owned.size, nodal.shape[1]))
        _gather(self.indptr, self.nodes, self.weights, np.ascontiguousarray(nodal, dtype=np.float64), out)
        return out

    def apply_transpose(self, values, n_nodes):
        """G^T @ values: nodal (n_nodes, k) from values at this rank's points (n_owned, k)."""
        values = np.ascontiguousarray(values, dtype=np.float64)
        out = np.zeros((n_nodes, values.shape[1]))
        _scatter(self.indptr, self.nodes, self.weights, values, out)
        return out


@dataclass(frozen=True)
class Solved:
    """What a static solve or a relaxation did. ``steps``: CG iterations (0 for a direct
    solve) or explicit relaxation steps; ``ratio``: FLAC's unbalanced-force ratio after it,
    the largest unbalanced force on a free dof over the largest internal one (the same
    measure on every back-end); ``method``: "lu", "cg" or "relaxation"."""

    steps: int
    ratio: float
    method: str


def outside_error(points, missing):
    """The error for points that no cell of the mesh contains."""
    idx = np.asarray(missing)
    shown = ", ".join(f"{i}: {np.round(points[i], 6).tolist()}" for i in idx[:5])
    return InputError(
        f"locate: {idx.size} point(s) lie outside the continuum mesh ({shown}{' ...' if idx.size > 5 else ''}); "
        "move them inside or enlarge the mesh.")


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

    def mobility_diagonal(self, emb, dt):
        """The diagonal of ``mobility`` per point and axis ((n, 3), every rank), for the
        tie's preconditioner; optional: None when a back-end does not provide it."""
        return None

    @abstractmethod
    def locate(self, points, previous=None, pad=0.0):
        """Embedding of points (n, 3), the same array on every rank. With ``previous`` (the
        embedding of the same points earlier), cells are kept while every point is still
        inside its cell and only the weights are updated; otherwise a full search. A point
        outside the mesh by at most ``pad`` (m) is embedded in the nearest cell, the field
        extrapolated linearly from it. Raises InputError naming the points that lie outside."""

    @abstractmethod
    def displacement_at(self, emb):
        """Displacement (n, 3) at the embedded points, on every rank."""

    @abstractmethod
    def velocity_at(self, emb):
        """Velocity (n, 3) at the embedded points, on every rank."""

    @abstractmethod
    def add_point_forces(self, emb, f):
        """Add G^T f (f: (n, 3) N, the same on every rank) to the nodal loads."""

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
        the update, ``fn`` is given the trial velocity at the embedded points (the velocity
        this step makes without the tie, (n, 3), on every rank) and returns point forces
        (n, 3) N that act during this step only; their work is booked as external."""

    @abstractmethod
    def mobility(self, emb, f, dt):
        """The velocity change (m/s, (n, 3), every rank) at the embedded points that point
        forces f (N, (n, 3)) acting for one step dt make: G (M + dt C)^-1 G^T f dt, with the
        held dofs fixed. Linear, symmetric, positive semi-definite in f."""

    @abstractmethod
    def stable_dt(self):
        """Largest stable explicit step, s."""

    @abstractmethod
    def energy(self):
        """dict of kinetic, strain, external work, damping dissipation (J)."""

    @abstractmethod
    def state(self):
        """The fields and running sums that a restart needs (displacement, velocity, energy
        books; not the point loads, which the coupling sets anew every step), as a dict of numpy arrays and floats on rank 0 (None on the
        other ranks). Keyed so that ``set_state`` can read it back on a continuum built the
        same way, on any number of ranks."""

    @abstractmethod
    def set_state(self, state):
        """Put back what ``state()`` returned (given on rank 0; the others may pass None)."""
