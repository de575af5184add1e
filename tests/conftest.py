import os

import pytest

os.environ.setdefault("FEMDEM_PROGRESS", "0")


def pytest_configure(config):
    # samples, calibrations and meshes go to a temporary cache, never the checkout's results/
    # (`make test` passes one FEMDEM_CACHE to both suites, so the MPI suite reuses the serial
    # suite's samples); under mpirun every rank gets rank 0's folder
    if not os.environ.get("FEMDEM_CACHE"):
        import tempfile

        from mpi4py import MPI

        world = MPI.COMM_WORLD
        folder = world.bcast(
            tempfile.mkdtemp(prefix="femdem_cache_") if world.rank == 0 else None, root=0
        )
        os.environ["FEMDEM_CACHE"] = folder
        config.femdem_cache = folder if world.rank == 0 else None
    # under mpirun the ranks share the cores as a case's do (femdem.io.case.Case): one pool of
    # cores // ranks threads each, or the threaded kernels (the bonded law's from 200 grains)
    # of every rank oversubscribe the machine, and a rank spinning in a collective starves them
    from mpi4py import MPI

    ranks = MPI.COMM_WORLD.size
    if ranks > 1 and "NUMBA_NUM_THREADS" not in os.environ:
        from femdem.numba_setup import configure

        configure(threads=max(1, (os.cpu_count() or 1) // ranks))


def pytest_collection_modifyitems(config, items):
    # The MPI tests only mean something under mpirun; `make test` runs them there.
    for item in items:
        if "tests/mpi/" in str(item.fspath).replace(os.sep, "/"):
            item.add_marker(pytest.mark.mpi)


def pytest_unconfigure(config):
    folder = getattr(config, "femdem_cache", None)
    if folder:
        import shutil

        shutil.rmtree(folder, ignore_errors=True)
