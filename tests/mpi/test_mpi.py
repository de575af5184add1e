"""Run under `.venv/bin/mpirun -n 2 python -m pytest tests/mpi` (make test does): the pieces
that must work on several ranks."""

import os
import runpy
import sys

import numpy as np
from mpi4py import MPI

from femdem.doctor import dolfinx_poisson

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
comm = MPI.COMM_WORLD


def run_case(tmp_path_factory, name, *options):
    """Run cases/<name>.py on every rank with ``options`` and --out a folder of rank 0's
    (returned; every rank has it)."""
    out = comm.bcast(str(tmp_path_factory.mktemp(name)) if comm.rank == 0 else None, root=0)
    argv = sys.argv
    try:
        sys.argv = [f"{name}.py", *options, "--out", out]
        runpy.run_path(os.path.join(ROOT, "cases", f"{name}.py"), run_name="__main__")
    finally:
        sys.argv = argv
    comm.Barrier()
    return out


def test_launched_on_two_ranks():
    assert comm.size == 2, "run this file under mpirun -n 2"


def test_distributed_dolfinx_solve_is_exact():
    assert dolfinx_poisson(comm, n=12) < 1e-10


def test_case_runs_with_dem_on_rank_zero(tmp_path_factory):
    # every rank takes part; only rank 0 writes
    out = run_case(tmp_path_factory, "demo_box", "--size", "3", "--strain", "0.03")
    if comm.rank == 0:
        files = os.listdir(out)
        assert "summary.json" in files and "particles.pvd" in files and "demo_box.png" in files


def test_continuum_benchmark_runs_on_two_ranks(tmp_path_factory):
    """The FEM distributed, the FDM throughput grid on rank 0 alone (it once waited for rank
    1 in every step), the timer's spread over ranks in the summary."""
    out = run_case(tmp_path_factory, "bench_continuum", "--smoke")
    if comm.rank == 0:
        import json

        summary = json.load(open(os.path.join(out, "summary.json")))
        assert summary["timers_over_ranks_s"]["continuum"]["min"] > 0
        assert {r["backend"] for r in summary["rows"]} == {"fem", "fdm"}


def test_dem_result_identical_on_each_rank():
    """The DEM core is deterministic: the same scene stepped on each rank agrees bit for bit."""
    from femdem.reference import liggghts_box as box

    sim = box.build(6, 4)
    sim.run(300)
    x = sim.p.x[np.argsort(sim.p.ids)]
    other = comm.bcast(x if comm.rank == 0 else None, root=0)
    assert np.array_equal(x, other)


def test_triaxial_shares_its_confinements_over_the_ranks(tmp_path_factory):
    """`mpirun -n 2 cases/triaxial.py --smoke`: each rank runs one of the two confinements
    with a DEM of its own, rank 0 gathers them in order; each row is the very computation
    of one rank alone with the same threads (recomputed here on the rank that ran it)."""
    import json

    from femdem.dem.softrock import SoftRock
    from femdem.problems.element_tests import CylinderCell, rock_sample, triaxial

    samples = comm.bcast(
        str(tmp_path_factory.mktemp("samples")) if comm.rank == 0 else None, root=0
    )
    out = run_case(tmp_path_factory, "triaxial", "--smoke", "--samples", samples)
    rows = comm.bcast(
        json.load(open(os.path.join(out, "summary.json")))["rows"] if comm.rank == 0 else None,
        root=0,
    )
    assert [r["confinement"] for r in rows] == [0.5e6, 2.5e6] and [r["rank"] for r in rows] == [
        0,
        1,
    ]
    mine = rows[comm.rank]
    rock = SoftRock()
    sample = rock_sample(rock, [0.6e-3, 0.6e-3, 1.2e-3], 0.52, 0, samples, shape="cylinder")
    res = triaxial(CylinderCell(sample, rock), mine["confinement"], 0.015, 800.0)
    assert float(res["q"].max()) == mine["q_peak"] and float(res["q"][-1]) == mine["q_final"]


def test_isotropic_runs_its_two_cases_on_two_ranks(tmp_path_factory):
    """`mpirun -n 2 cases/isotropic.py --smoke`: with and without far field on one rank
    each, gathered on rank 0 into one summary with both."""
    import json

    samples = comm.bcast(
        str(tmp_path_factory.mktemp("samples")) if comm.rank == 0 else None, root=0
    )
    out = run_case(tmp_path_factory, "isotropic", "--smoke", "--samples", samples)
    if comm.rank == 0:
        summary = json.load(open(os.path.join(out, "summary.json")))
        assert summary["far"]["p_peak"] > 0 and summary["nofar"]["p_peak"] > 0
        assert "report" not in summary["far"] and summary["timing"]["ratio"] > 0
        assert {"history_far.csv", "history_nofar.csv", "isotropic.png"} <= set(os.listdir(out))
