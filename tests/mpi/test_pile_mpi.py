"""The pile under mpirun -n 2 (DEM on rank 0, FEM distributed) follows the one-rank run to
1e-8 over the start of the smoke scene's jacking. Later the two drift apart: the FEM's sums
differ in the last bit between partitions and the granular system amplifies that (the note
of issue 11 says how soon)."""

import numpy as np
from mpi4py import MPI

from femdem.problems.pile import PileRun, PileScene

SMOKE = dict(scale=2.5, dem_radius=1.6, dem_depth=2.5, chamber_radius=5.0, chamber_height=6.0, depth=0.15,
             velocity=1.5)


def _curve(comm, steps):
    run = PileRun(PileScene(**SMOKE), backend="fem", comm=comm, log=lambda *a: None)
    rows = run.run(records=200, max_steps=steps)
    return np.array([[r["pile_disp_m"], r["F_total_N"], r["F_tip_N"], r["bonds_broken"]] for r in rows]) \
        if comm.rank == 0 else None


def test_pile_on_two_ranks_follows_one_rank():
    world = MPI.COMM_WORLD
    assert world.size == 2
    two = _curve(world, 8000)            # first: its rank 0 makes the samples and mesh the others reuse
    one = _curve(MPI.COMM_SELF, 8000)
    if world.rank == 0:
        assert two.shape == one.shape and two.shape[0] > 20
        assert one[:, 1].max() > 0.5                  # the pile is loaded
        scale = np.abs(one).max(axis=0)
        assert np.all(np.abs(two - one) <= 1e-8 * scale), np.abs(two - one).max(axis=0) / scale
