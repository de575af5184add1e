"""The continuum contract's point sets under mpirun: each rank passes its own points (their
number differs from rank to rank, and may be 0) and gets back the values at them, on both
back-ends (dolfinx distributed over the ranks; the FDM grid on rank 0), equal to one rank
holding all the points."""

import numpy as np
import pytest
from mpi4py import MPI

from femdem.continuum.fdm import FDMContinuum
from femdem.continuum.fdm_grid import box_grid
from femdem.continuum.fem import FEMContinuum
from femdem.errors import InputError
from meshes import load, prism

WORLD = MPI.COMM_WORLD
E, NU = 1.0e9, 0.3
BCS = [("fixed", "x0")]


def cube(kind, comm, **kw):
    if kind == "fem":
        # (written once, by WORLD's rank 0)
        path = prism.build(length=1.0, width=1.0, size=0.3, comm=WORLD)
        return FEMContinuum(load(path, comm), E, NU, **kw)
    g = box_grid(np.linspace(0, 1, 5), np.array([0, 0.2, 0.5, 1.0]), np.linspace(0, 1, 4) ** 1.3)
    return FDMContinuum(g, E, NU, comm=comm, **kw)


def points():
    """25 points inside the cube (the same on every rank) and each rank's share of them:
    rank 0 none, the others every (size-1)-th from their offset, in reverse order."""
    pts = np.random.default_rng(3).uniform(0.05, 0.95, (25, 3))
    k, n = WORLD.rank, WORLD.size
    mine = np.arange(pts.shape[0])[k - 1 :: n - 1][::-1] if k > 0 else np.zeros(0, np.int64)
    return pts, mine


@pytest.mark.mpi
@pytest.mark.parametrize("kind", ["fem", "fdm"])
def test_each_rank_gets_the_values_at_its_own_points(kind):
    assert WORLD.size >= 2
    pts, mine = points()
    f = np.random.default_rng(4).normal(0.0, 1e3, pts.shape)
    fields = {}
    for comm, ask in [(WORLD, mine), (MPI.COMM_SELF, np.arange(pts.shape[0]))]:
        c = cube(kind, comm, mode="dynamic", rho=2000.0, bcs=BCS)
        emb = c.locate(pts[ask])
        assert emb.n_points == ask.size
        c.add_point_forces(emb, f[ask])
        dt = 0.9 * c.stable_dt()
        for _ in range(30):
            c.advance(dt)
        out = np.full((pts.shape[0], 3, 3), np.nan)
        out[ask, 0] = c.displacement_at(emb)
        out[ask, 1] = c.velocity_at(emb)
        out[ask, 2] = c.mobility(emb, f[ask], dt)
        fields[comm is WORLD] = (out, c.energy())
    (par, e_par), (one, e_one) = fields[True], fields[False]
    # every rank's points (rank 0: none) against the one-rank run at the same points
    for q in range(3):
        scale = np.abs(one[:, q]).max()
        assert np.abs(par[mine, q] - one[mine, q]).max(initial=0.0) <= 1e-10 * scale, q
    # the forces of all ranks' points were applied once each: the same energy
    assert abs(e_par["work"] - e_one["work"]) <= 1e-10 * abs(e_one["work"])
    assert WORLD.allreduce(mine.size) == pts.shape[0]


@pytest.mark.mpi
@pytest.mark.parametrize("kind", ["fem", "fdm"])
def test_a_static_load_from_points_spread_over_ranks(kind):
    pts, mine = points()
    f = np.random.default_rng(5).normal(0.0, 1e4, pts.shape)
    probe = np.array([[0.9, 0.5, 0.5], [0.5, 0.1, 0.8]])
    u = []
    for comm, ask in [(WORLD, mine), (MPI.COMM_SELF, np.arange(pts.shape[0]))]:
        c = cube(kind, comm, bcs=BCS)
        c.add_point_forces(c.locate(pts[ask]), f[ask])
        c.solve()
        u.append(c.displacement_at(c.locate(probe)))  # every rank asks for the probes
    # (the FDM relaxes to a ratio of 1e-9: loads summed in another order stop it elsewhere)
    assert np.abs(u[0] - u[1]).max() <= (1e-10 if kind == "fem" else 1e-6) * np.abs(u[1]).max()


@pytest.mark.mpi
@pytest.mark.parametrize("kind", ["fem", "fdm"])
def test_a_point_outside_on_one_rank_is_refused_on_every_rank(kind):
    c = cube(kind, WORLD)
    pts = (
        np.array([[0.5, 0.5, 0.5], [1.5, 0.5, 0.5]])
        if WORLD.rank == WORLD.size - 1
        else np.array([[0.2, 0.2, 0.2]])
    )
    with pytest.raises(InputError, match=f"1 point\\(s\\) lie outside.*1 of rank {WORLD.size - 1}"):
        c.locate(pts)
    # and the embedding of moved points keeps its cells while they stay inside them
    emb = c.locate(pts[:1])
    again = c.locate(pts[:1] + 1e-6, previous=emb)
    assert again.reused and again.n_points == 1
