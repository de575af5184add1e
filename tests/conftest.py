import os

import pytest

os.environ.setdefault("FEMDEM_PROGRESS", "0")


def pytest_collection_modifyitems(config, items):
    # The MPI tests only mean something under mpirun; `make test` runs them there.
    for item in items:
        if "tests/mpi/" in str(item.fspath).replace(os.sep, "/"):
            item.add_marker(pytest.mark.mpi)
