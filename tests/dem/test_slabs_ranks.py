"""The spatial decomposition's MPI tests (``tests/mpi/test_slabs_mpi.py``) on three ranks, where a
middle rank has two neighbours (``make test`` runs the MPI tests on two)."""

import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def test_decomposition_on_three_ranks():
    mpirun = os.path.join(os.path.dirname(sys.executable), "mpirun")
    res = subprocess.run(
        [
            mpirun,
            "-n",
            "3",
            sys.executable,
            "-m",
            "pytest",
            "-p",
            "no:cacheprovider",
            "-q",
            os.path.join(ROOT, "tests", "mpi", "test_slabs_mpi.py"),
            os.path.join(ROOT, "tests", "mpi", "test_distributed_mpi.py"),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-2000:]
    # every test of the two files ran and passed on each rank (none skipped for the rank count)
    files = [
        os.path.join(ROOT, "tests", "mpi", f)
        for f in ("test_slabs_mpi.py", "test_distributed_mpi.py")
    ]
    tests = sum(open(f).read().count("\ndef test_") for f in files)
    assert f"{tests} passed" in res.stdout and "failed" not in res.stdout
