"""The coupling with its DEM spread over the ranks (a DistributedSimulation): each rank hands
the continuum the shell grains it owns and gets their displacements back. The same coupled
scene with the DEM on rank 0 is the reference: positions, velocities, the shell's continuum
displacements and the coupled ledger agree to roundoff, on both back-ends and both
handshakes, also when shell grains change rank in the middle of the run (their values go
with them and the shell is located again)."""

import os

import numpy as np
import pytest
from lattices import D, E, cube, lattice
from mpi4py import MPI

from femdem.coupling import Coupling, Overlap, box_core
from femdem.dem import Simulation
from femdem.dem.distributed import DistributedSimulation
from femdem.dem.lattice import matched_law

WORLD = MPI.COMM_WORLD
NF = 4  # free grains a side in a one-grain shell: 6^3 grains, 152 in the shell
BCS = [("traction", "z1", 1e4), ("roller", "z0", 2), ("roller", "x0", 0), ("roller", "y0", 1)]


def scene(spread, backend, handshake, n_sub):
    """The layer tests' dynamic block (DEM springs 30x stiffer, undamped) with its DEM on
    rank 0 or spread in slabs along x."""
    c = cube(NF + 6, backend, bcs=BCS, mode="dynamic")
    p = lattice([2 * D] * 3, (NF + 2,) * 3, overlap=2e-3)
    law = matched_law(E, D)
    law.params[0] *= 30.0
    opts = dict(local_damping=0.0, skin=0.1 * D)
    if spread:
        sim = DistributedSimulation(
            WORLD, p if WORLD.rank == 0 else None, law, axis=0, rebalance_every=0, **opts
        )
    else:
        sim = Simulation(p, law, **opts) if WORLD.rank == 0 else None
    ov = Overlap(box_core([3 * D] * 3, [(NF + 3) * D] * 3), thickness=D)
    return Coupling(sim, c, ov, handshake=handshake, n_sub=n_sub, comm=WORLD)


def snapshot(cp):
    """Positions and velocities of every grain and the shell's G u, by grain id, on every
    rank; the ledger; and the velocity one step of the largest contact force gives the
    lightest grain (m/s: the velocities are sums of such terms, mostly cancelling in this
    pre-compressed lattice, so their roundoff is of that scale, some 30x the largest velocity)."""
    sim = cp.sim
    if cp.spread:
        x, v = sim.gathered("x"), sim.gathered("v")
        kick = WORLD.allreduce(float(np.abs(sim.cf[:, :3]).max(initial=0.0)), op=MPI.MAX)
        kick *= cp.dt / WORLD.allreduce(float(sim.p.m.min(initial=np.inf)), op=MPI.MIN)
    else:
        p = sim.p if WORLD.rank == 0 else None
        x, v, kick = WORLD.bcast(
            (
                p.x[np.argsort(p.ids)],
                p.v[np.argsort(p.ids)],
                cp.dt * np.abs(sim.cf[:, :3]).max() / p.m.min(),
            )
            if p is not None
            else None,
            root=0,
        )
    ids = np.concatenate(WORLD.allgather(cp.port.ids))
    uS = np.concatenate(WORLD.allgather(cp.uS))[np.argsort(ids)]
    return x, v, uS, cp.energy_balance(), kick


def shift_a_cut(cp):
    """Move the cut between ranks 0 and 1 down by one grain layer and rebuild (both scenes get the
    rebuild and its fresh ledger): the shell grains of that layer change rank."""
    sim = cp.sim
    if cp.spread:
        sim.slabs.cuts[1] -= D
    if sim is not None:
        sim.state_changed()


@pytest.mark.parametrize(
    "backend,handshake,n_sub",
    [("fem", "layer", 2), ("fdm", "layer", 1), ("fem", "bridging", 1), ("fdm", "bridging", 2)],
)
def test_a_spread_dem_couples_as_one_on_rank_zero(backend, handshake, n_sub):
    assert WORLD.size >= 2
    runs = {}
    for spread in (False, True):
        cp = scene(spread, backend, handshake, n_sub)
        assert cp.n == n_sub
        owned = WORLD.allgather(cp.port.ids.size)
        cp.run(40)
        shift_a_cut(cp)
        cp.run(40)
        runs[spread] = (snapshot(cp), owned, WORLD.allgather(cp.port.ids.size))
    (x1, v1, u1, e1, kick), _, _ = runs[False]
    (x2, v2, u2, e2, _), before, after = runs[True]
    # grains changed rank
    assert sum(before) == sum(after) == 152 and min(before) > 0 and before != after
    assert np.abs(x2 - x1).max() <= 1e-10 * np.abs(x1).max()
    # (measured 1e-11)
    assert np.abs(v2 - v1).max() <= 1e-10 * kick and np.abs(v1).max() > 1e-3 * kick
    assert np.abs(u2 - u1).max() <= 1e-10 * np.abs(u1).max() and np.abs(u1).max() > 0
    for k in ("dem_energy", "continuum_energy", "W_point", "W_shell", "created"):
        assert abs(e2[k] - e1[k]) <= 1e-10 * e1["scale"], (k, e1[k], e2[k])
    assert abs(e2["relative_error"]) < 0.01


@pytest.mark.parametrize("backend,handshake", [("fem", "bridging"), ("fdm", "layer")])
def test_a_spread_coupled_scene_resumes_bit_for_bit(tmp_path_factory, backend, handshake):
    """Each rank saves its part of the DEM (DistributedSimulation.save) and its shell's
    coupling values (Coupling.state: each rank its own); a scene built afresh takes them back
    (the continuum's part from rank 0) and runs on with the same bits as the straight run,
    across a cut moved before the save (the grains sit on other ranks than the fresh scene's)."""
    import pickle

    folder = WORLD.bcast(str(tmp_path_factory.mktemp("spread")) if WORLD.rank == 0 else None)
    path = os.path.join(folder, "dem")
    straight = scene(True, backend, handshake, 1)
    straight.run(10)
    shift_a_cut(straight)
    straight.run(30)
    first = scene(True, backend, handshake, 1)
    first.run(10)
    shift_a_cut(first)
    first.run(15)
    first.sim.save(path)
    saved = pickle.dumps(first.state())
    again = scene(True, backend, handshake, 1)
    sim = DistributedSimulation.resume(WORLD, path)
    again.set_state(pickle.loads(saved), sim=sim)
    again.run(15)
    for name in ("x", "v", "w"):
        assert np.array_equal(again.sim.gathered(name), straight.sim.gathered(name)), name
    assert np.array_equal(again.uS, straight.uS) and np.array_equal(
        again.port.ids, straight.port.ids
    )
    assert again.energy_balance() == straight.energy_balance()
