import os

import pytest

os.environ.setdefault("FEMDEM_PROGRESS", "0")


def pytest_configure(config):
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
