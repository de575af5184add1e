"""An element cell with its DEM spread over the ranks (``TriaxialCell(..., comm=)``): a bonded
calcarenite cube consolidated and compressed isotropically on every rank of the run gives the
one-rank cell's response. Local damping (0.7, the authors' consolidation damping) parts the two
runs grain by grain in time, so the cell's measures are compared, not its grains."""

import numpy as np
from mpi4py import MPI

from femdem.dem.softrock import SoftRock
from femdem.io.cache import cache_folder
from femdem.problems.element_tests import TriaxialCell, isotropic, rock_sample

ROCK = SoftRock().upscaled(2.0)


def _isotropic(comm, sample):
    cell = TriaxialCell(sample, ROCK, comm=comm)
    res = isotropic(cell, 1e5, 0.03, 100.0)
    coord = cell.coordination()
    return cell, res, coord


def test_an_isotropic_test_with_its_dem_over_the_ranks_follows_one_rank():
    world = MPI.COMM_WORLD
    cache = cache_folder("samples")  # (the suite's FEMDEM_CACHE, the same folder on every rank)
    sample = rock_sample(ROCK, [2e-3] * 3, 0.52, 0, cache) if world.rank == 0 else None
    world.Barrier()
    if world.rank != 0:
        sample = rock_sample(ROCK, [2e-3] * 3, 0.52, 0, cache)  # (rank 0 made it)
    cell, res, coord = _isotropic(world, sample)
    if world.size > 1:
        assert cell.sim.n_total == len(sample.r) and cell.sim.n_own < len(sample.r)
    if world.rank == 0:
        one_cell, one, one_coord = _isotropic(MPI.COMM_SELF, sample)
        assert len(res["p"]) == len(one["p"]) > 3
        # the stress path (measured: within 1e-4) and the bond breaks (18 of 3,093 by 3 %
        # volumetric strain) of the cube, and the coordination at the end
        assert np.allclose(res["p"], one["p"], rtol=1e-3)
        assert one["broken"][-1] > 5 and abs(res["broken"][-1] - one["broken"][-1]) <= 2
        assert cell.bonds0 == one_cell.bonds0
        assert coord.keys() == one_coord.keys()
        assert abs(coord["bonds"] - one_coord["bonds"]) < 1e-3 * one_coord["bonds"]
