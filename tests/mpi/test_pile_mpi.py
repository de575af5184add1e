"""The pile under mpirun -n 2 (DEM on rank 0, FEM distributed) follows the one-rank run to
1e-10 over its first three rows in the smoke scene, and to 1e-4 up to the row where the pile
loads the rock. The two runs differ only in the FEM's last bits (its sums differ between
partitions), and the settling rock amplifies that: the spins of its grains grow the
difference by one and a half to two decades per row at first, by up to five and a half where
a contact forms, and how fast depends on the realization. The bounds come from eighteen
(2026-12-22), each the FEM partitioned and the DEM spread against one rank (``_curve``'s runs with
``PileScene(**SMOKE, far_E=E, far_nu=nu)``), the far field's E and nu given as calibrated by the
code before and after the step's kernels shared one set of chunks (2.656456e8 and 2.656458e8 Pa,
apart by 9e-7 relative: the calibration's wall reactions are summed in other chunks), with E 2e-6
above and 4e-6 below the latter, nu 0.0047 and nu 0: rows 0 to 2 at most 1.0e-12, row 3 from 3e-12
to 5e-8, up to loading 1.1e-6 to 1.6e-5, ten rows after it at most 5e-3, mean force over the loaded
rows within 6.6e-4 (the pile reaches the rock at row 16 of 27, after its ramp from rest). After
loading a grain failure that falls on another step in the two runs takes single rows to
several per cent (9e-2 at row 21 of 27 on one host, below 1e-2 to the end on another: the
compiled code's roundoff differs between processors), so the rows after that are compared
through their mean force (the notes of issues 11, 12 and 15 have the figures)."""

import numpy as np
from mpi4py import MPI

from femdem.problems.pile import SMOKE, PileRun, PileScene

KEYS = ("F_total_N", "F_tip_N", "bonds_broken", "shell_disp_d50", "continuum_J", "strain_J")


def _curve(comm, steps, spread=False):
    run = PileRun(
        PileScene(**SMOKE), backend="fem", comm=comm, log=lambda *a: None, spread_dem=spread
    )
    assert run.spread == spread
    rows = run.run(records=200, max_steps=steps)
    return np.array([[r[k] for k in KEYS] for r in rows]) if comm.rank == 0 else None


def test_pile_on_two_ranks_follows_one_rank():
    world = MPI.COMM_WORLD
    assert world.size == 2
    two = _curve(world, 4000)  # first: its rank 0 makes the samples and mesh the others reuse
    one = _curve(MPI.COMM_SELF, 4000)
    if world.rank == 0:
        assert two.shape == one.shape and two.shape[0] > 10
        loaded = np.flatnonzero(one[:, 0] > 0.0)
        # from rest 0.01 D above the rock, over its ramp
        assert loaded.size > 3 and 5 < loaded[0] < 20
        # the shell and far field move
        assert np.all(one[: loaded[0], 3] > 0) and np.all(one[: loaded[0], 4] > 0)
        scale = np.abs(one).max(axis=0)
        rel = (np.abs(two - one) / scale).max(axis=1)
        # the rock settling against the far field: the same to 1e-10 at first (a wrong exchange
        # differs at once), then the spins' amplification of the FEM's last bits (the docstring) ...
        assert np.all(rel[:3] <= 1e-10) and np.all(rel[: loaded[0]] <= 1e-4), rel
        # ... once the pile loads the grains, the differences in where they were grow (some 3e-4 at
        # the first loaded row) ...
        assert np.all(rel[: loaded[0] + 10] <= 1e-2), rel
        # ... until a grain failure falls on another step: the mean force over the loaded rows
        f1, f2 = one[loaded, 0].mean(), two[loaded, 0].mean()
        assert abs(f2 - f1) <= 0.05 * f1, (f1, f2, rel)


def test_pile_resumed_on_two_ranks_equals_the_straight_run():
    """Saved part-way under two ranks (FEM distributed, its fields gathered by node position)
    and resumed under two ranks: the same rows as the run that went straight on."""
    import pickle

    world = MPI.COMM_WORLD
    scene = PileScene(**SMOKE)
    run = PileRun(scene, backend="fem", comm=world, log=lambda *a: None)
    run.run(records=200, max_steps=1500)
    st = run.state()
    saved = pickle.dumps(st) if world.rank == 0 else None
    run.run(records=200, max_steps=3000)
    again = PileRun(
        scene,
        backend="fem",
        comm=world,
        log=lambda *a: None,
        resume=pickle.loads(saved) if world.rank == 0 else None,
    )
    again.run(records=200, max_steps=3000)
    if world.rank == 0:

        def strip(rows):
            return [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]

        assert len(run.rows) > 10 and strip(again.rows) == strip(run.rows)
        assert np.array_equal(again.sim.p.x, run.sim.p.x)
    e1, e2 = run.energy(), again.energy()
    assert e1 == e2


def test_pile_with_its_dem_spread_follows_the_dem_on_rank_zero(tmp_path_factory):
    """The rock consolidated on rank 0, then spread over both ranks for the jacking
    (DistributedSimulation.spread, the coupling's shell handed over by the ranks that own its
    grains), against the same run with the DEM on rank 0 (the FEM partitioned alike): the
    two differ in the DEM's sums only, by the bounds of the test above. The spread run is
    saved part-way (each rank its part, then the main file) and resumed from the files in a
    fresh run, which must give the straight run's rows bit for bit."""
    from femdem.io.checkpoint import Checkpoints, load, load_part

    world = MPI.COMM_WORLD
    here = _curve(world, 4000)
    path = world.bcast(
        str(tmp_path_factory.mktemp("spread") / "checkpoint.pkl") if world.rank == 0 else None
    )
    scene = PileScene(**SMOKE)
    run = PileRun(scene, backend="fem", comm=world, log=lambda *a: None, spread_dem=True)
    run.run(records=200, max_steps=1500)
    ckpt = Checkpoints(path)
    run.save(ckpt, 1500)
    run.save(ckpt, 1500)  # a second set replaces the first: one part per rank left
    ckpt.close()
    rows = run.run(records=200, max_steps=4000)
    spread = np.array([[r[k] for k in KEYS] for r in rows]) if world.rank == 0 else None
    import glob

    assert len(glob.glob(path + ".*.rank*of2")) == 2
    saved = load(path)
    saved["part"] = load_part(world, path, saved)
    again = PileRun(
        scene, backend="fem", comm=world, log=lambda *a: None, spread_dem=True, resume=saved
    )
    assert again.spread and 0 < len(again.rows) < len(rows)
    again.run(records=200, max_steps=4000)
    strip = lambda rows: [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]  # noqa: E731
    assert strip(again.rows) == strip(run.rows)  # (on every rank: the records are collective)
    assert np.array_equal(again.sim.gathered("x"), run.sim.gathered("x"))
    assert again.energy() == run.energy()
    if world.rank == 0:
        assert spread.shape == here.shape and here.shape[0] > 10
        loaded = np.flatnonzero(here[:, 0] > 0.0)
        assert loaded.size > 3 and 5 < loaded[0] < 20
        rel = (np.abs(spread - here) / np.abs(here).max(axis=0)).max(axis=1)
        assert np.all(rel[:3] <= 1e-10) and np.all(rel[: loaded[0]] <= 1e-4), rel
        assert np.all(rel[: loaded[0] + 10] <= 1e-2), rel
        f1, f2 = here[loaded, 0].mean(), spread[loaded, 0].mean()
        assert abs(f2 - f1) <= 0.05 * f1, (f1, f2, rel)
        # breaks
        assert np.array_equal(spread[:, 2], here[:, 2]) or abs(spread[-1, 2] - here[-1, 2]) <= 2


def test_the_all_dem_pile_on_two_ranks_follows_one_rank():
    """The all-DEM reference (the chamber all DEM, its wall a servo at p0) under two ranks.
    With its DEM on rank 0 the other rank only takes part in the collectives, and must keep
    the step count as rank 0 jumps from record to record past the ramp (it once fell out of
    step and hung): the same rows, bit for bit, as one rank. Spread over both ranks (the DEM's
    sums differ in order), the rows follow one rank's to roundoff until the first contact
    event in the rock, and within the noise floor after it, at the pile's default (Gershgorin)
    step. The floor, measured on 2026-12-24 (AMD EPYC): five one-rank runs, each with a random
    half of the grains' coordinates moved by one ulp, against the unmoved one: the first four
    records within 9.6e-13, then an event (a contact's state flips) between records 4 and 8
    lifts the rows before the pile touches to 3.1e-5 - 2.1e-4 and the first loaded row to
    9.0e-5 - 6.6e-4 (of each column's largest value); the mean force 2.5e-4 at most. The
    spread run there: 3.3e-12 at record 5, 1.9e-5 before the touch, 4.9e-4 at it, 1.5e-4 on the
    mean force. (An earlier bound of 1e-5 through the first loaded row held on other machines
    and is under this floor.)"""
    world = MPI.COMM_WORLD
    scene = PileScene(**{**SMOKE, "chamber_radius": 1.6, "chamber_height": 2.5, "outer": "stress"})

    def rows(comm, spread=False):
        run = PileRun(scene, backend=None, comm=comm, log=lambda *a: None, spread_dem=spread)
        assert run.spread == spread and run.sim.servos if comm.rank == 0 else True
        out = run.run(records=200, max_steps=8000)
        return run, np.array(
            [
                [r[k] for k in ("F_total_N", "F_tip_N", "bonds_broken", "kinetic_J", "strain_J")]
                for r in out
            ]
        ) if comm.rank == 0 else None

    run2, two = rows(world)  # first: its rank 0 makes the sample the others reuse
    ramp = (
        run2.comm.bcast(run2.sim.time if world.rank == 0 else None)
        > 2 * scene.ramp * scene.diameter / scene.velocity
    )
    assert ramp  # past the ramp: the records were jumped to
    _, spread = rows(world, spread=True)
    try:
        if world.rank == 0:
            _, one = rows(MPI.COMM_SELF)
            assert one.shape[0] > 10 and np.array_equal(two, one)
            loaded = np.flatnonzero(one[:, 0] > 0.0)
            assert loaded.size > 3
            rel = (np.abs(spread - one) / np.abs(one).max(axis=0)).max(axis=1)
            assert spread.shape == one.shape and np.all(rel[:4] <= 1e-9), rel
            # (three times the floor's largest, 6.6e-4)
            assert np.all(rel[: loaded[0] + 1] <= 2e-3), rel
            assert (
                abs(spread[loaded, 0].mean() - one[loaded, 0].mean())
                <= 0.05 * one[loaded, 0].mean()
            ), rel
    finally:
        world.barrier()  # a failure on rank 0 must not leave rank 1 here while rank 0 goes on
