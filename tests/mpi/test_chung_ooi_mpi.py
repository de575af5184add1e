"""Chung & Ooi's impacts with the scene spread over the ranks (cases/chung_ooi.py
--spread-dem) against the same scene as one Simulation: one or two grains, so every sum has
one term and the answers must be the same to the last bit. In the two-sphere impacts each
rank owns one sphere, so the contact, its Mindlin history and its reaction cross the cut."""

import numpy as np
import pytest
from mpi4py import MPI

from femdem.dem import HertzMindlinLaw, Particles
from femdem.reference import chung_ooi as co


def test_two_spheres_spread_put_one_sphere_on_each_rank():
    world = MPI.COMM_WORLD
    assert world.size == 2
    p = Particles([[-0.0101, 0, 0], [0.0101, 0, 0]], [0.01, 0.01], density=2800.0)
    sim = co.simulation(
        p if world.rank == 0 else None,
        HertzMindlinLaw(E=48e9, nu=0.2),
        comm=world,
        dt=1e-8,
        skin=0.002,
    )
    assert world.allgather(sim.n_own) == [1, 1]


@pytest.mark.parametrize(
    "test,args",
    [(co.test1, ("glass",)), (co.test4, (60.0,)), (co.test6, ("nylon", 2.0)), (co.test8, (2.0,))],
)
def test_impact_spread_equals_one_simulation(test, args):
    world = MPI.COMM_WORLD
    spread = test(*args, comm=world)
    alone = test(*args) if world.rank == 0 else None
    alone = world.bcast(alone, root=0)
    for key, value in spread.items():
        if isinstance(value, tuple):
            assert value[0] == alone[key][0], (key, value, alone[key])


def test_opposite_spins_spread_equal_one_simulation_and_mirror():
    world = MPI.COMM_WORLD
    spread = co.test7(comm=world)
    alone = world.bcast(co.test7() if world.rank == 0 else None, root=0)
    for a, b in zip(spread, alone):
        assert np.array_equal(a, b)
    x, v, w = spread
    # the mirror, exactly
    assert np.abs(v[0] + v[1]).max() == 0.0 and np.abs(w[0] + w[1]).max() == 0.0
