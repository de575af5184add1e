"""A pile run saved part-way and resumed in a fresh PileRun continues bit for bit, on both
far-field back-ends and for the all-DEM reference (the smoke scene; the samples are cached
in the suite's FEMDEM_CACHE, which the MPI pile test reuses)."""

import pickle

import numpy as np
import pytest
from mpi4py import MPI

from femdem.errors import InputError
from femdem.problems.pile import RUN_STATE_VERSION, SMOKE, PileRun, PileScene


def quiet(*a, **k):
    pass


@pytest.mark.parametrize("backend", ["fdm", "fem", None])
def test_resumed_pile_run_equals_the_straight_one(backend):
    scene = (
        PileScene(**SMOKE)
        if backend
        else PileScene(**{**SMOKE, "chamber_radius": 2.6, "chamber_height": 3.4})
    )
    run = PileRun(scene, backend=backend, comm=MPI.COMM_SELF, log=quiet)
    run.run(records=200, max_steps=1500)
    saved = pickle.dumps(run.state())
    run.run(records=200, max_steps=3000)  # straight on
    again = PileRun(
        scene, backend=backend, comm=MPI.COMM_SELF, log=quiet, resume=pickle.loads(saved)
    )
    assert again.sim.steps < run.sim.steps
    again.run(records=200, max_steps=3000)
    strip = lambda rows: [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]  # noqa: E731
    assert len(run.rows) > 10 and strip(again.rows) == strip(run.rows)
    assert again.sim.steps == run.sim.steps
    a, b = again.sim.p, run.sim.p
    assert np.array_equal(a.x, b.x) and np.array_equal(a.v, b.v) and np.array_equal(a.w, b.w)
    assert again.energy() == run.energy()
    assert again.pile.force.tolist() == run.pile.force.tolist()
    # the rows' wall time goes on from the saved run's, not from the resumed process's start
    before = pickle.loads(saved)
    later = [r["wall_s"] for r in again.rows[len(before["rows"]) :]]
    assert later and min(later) >= before["wall_s"] and later == sorted(later)
    # and so does the jacking's, which the summary's rate divides by
    assert again.jacking_s() > before["jack_s"] > 0
    if backend == "fdm":  # a state saved before the jacking time was kept: unknown, not wrong
        del before["jack_s"]
        # and its rock stepped serial, as by a process on one thread: this one's threads go on
        before["rock"].sim.use_threads(parallel=False)
        said = []
        old = PileRun(scene, backend=backend, comm=MPI.COMM_SELF, log=said.append, resume=before)
        assert old.jacking_s() is None
        threaded = old.sim.p.n >= old.sim.law.parallel_min and old.sim.nthreads > 1
        assert old.sim.parallel == threaded
        assert any("it goes on threaded" in m for m in said) == threaded


def test_a_checkpoint_of_another_scene_is_refused():
    scene = PileScene(**SMOKE)
    st = {
        "version": RUN_STATE_VERSION,
        "scene": {**vars(scene), "seed": 1},
        "backend": "fdm",
        "handshake": "layer",
    }
    with pytest.raises(InputError, match="another run"):
        PileRun(scene, backend="fdm", comm=MPI.COMM_SELF, log=quiet, resume=st)


def test_a_run_state_of_another_version_is_refused_by_its_version():
    """Refused before the scene is compared or anything is built; a state saved before states
    had versions (no "version") is version 0, refused too."""
    scene = PileScene(**SMOKE)
    st = {
        "version": RUN_STATE_VERSION + 1,
        "scene": vars(scene),
        "backend": "fdm",
        "handshake": "layer",
    }
    with pytest.raises(
        InputError,
        match=f"version {RUN_STATE_VERSION + 1}; this femdem reads version "
        f"{RUN_STATE_VERSION} only",
    ):
        PileRun(scene, backend="fdm", comm=MPI.COMM_SELF, log=quiet, resume=st)
    versionless = {"scene": vars(scene), "backend": "fdm", "handshake": "layer"}
    with pytest.raises(InputError, match="version 0;"):
        PileRun(scene, backend="fdm", comm=MPI.COMM_SELF, log=quiet, resume=versionless)


def test_an_outgrown_step_stops_with_a_checkpoint_and_resumes_with_new_steps(monkeypatch, tmp_path):
    """The DEM's stable step halves mid-jacking (the network stiffened; here made so by
    halving the bound once): the run stops at the end of that coupled step with a checkpoint
    and StepOutgrownError on every rank, nothing lost; resumed from it, the DEM step and the
    coupling's sub-cycling are chosen again for the new bound, and the run goes on to its end
    with the energy still accounted for."""
    from femdem.dem import Simulation
    from femdem.errors import StepOutgrownError
    from femdem.io.checkpoint import Checkpoints, load

    scene = PileScene(**SMOKE)
    run = PileRun(scene, backend="fdm", comm=MPI.COMM_SELF, log=quiet)
    run.run(records=200, max_steps=600)
    dt0, n0, rows0 = run.sim.dt, run.cp.n, len(run.rows)
    real = Simulation.stable_dt
    monkeypatch.setattr(Simulation, "stable_dt", lambda self: 0.5 * real(self))
    ckpt = Checkpoints(str(tmp_path / "checkpoint.pkl"))
    with pytest.raises(
        StepOutgrownError,
        match="stopped at the end of the coupled step, checkpoint written to .*--resume",
    ):
        run.run(records=200, max_steps=6000, checkpoint=ckpt)
    ckpt.close()
    monkeypatch.undo()
    saved = load(str(tmp_path / "checkpoint.pkl"))
    assert saved["rock"].sim.outgrown and saved["k"] == run._k and len(saved["rows"]) >= rows0
    stopped = saved["rock"].sim.steps
    logs = []
    again = PileRun(scene, backend="fdm", comm=MPI.COMM_SELF, log=logs.append, resume=saved)
    assert again.sim.outgrown is None and again.refits == 1
    assert (
        again.sim.dt == pytest.approx(again.sim.safety * again.sim.dt_stable)
        and again.sim.dt < 0.6 * dt0
    )
    assert again.cp.dt == again.sim.dt and again.cp.n > n0  # more DEM steps per continuum step
    assert any("step re-derived" in m for m in logs)
    again.run(records=200, max_steps=3000)
    assert again.sim.steps > stopped and len(again.rows) > len(saved["rows"])
    # (measured 4.4e-4; 1.9e-4 straight at this depth)
    assert abs(again.energy()["relative"]) < 1e-3


def test_a_resumed_run_keeps_the_far_field_it_began_with(monkeypatch):
    """The checkpoint's E and nu, not a new measure (which another machine or femdem can make
    another); a checkpoint saved before it kept them is measured again, with a warning."""
    from femdem.problems.calibration import Calibration

    scene = PileScene(**SMOKE)
    run = PileRun(scene, backend="fdm", comm=MPI.COMM_SELF, log=quiet)
    run.run(records=200, max_steps=600)
    saved = run.state()
    assert saved["elastic"] == run.elastic and not run.elastic_remeasured
    began = {**saved["elastic"], "E": 1.25 * saved["elastic"]["E"]}
    measured = Calibration.far_field

    def refuse(self):
        raise AssertionError("measured again")

    monkeypatch.setattr(Calibration, "far_field", refuse)
    again = PileRun(
        scene,
        backend="fdm",
        comm=MPI.COMM_SELF,
        log=quiet,
        resume={**pickle.loads(pickle.dumps(saved)), "elastic": began},
    )
    assert again.elastic == began and not again.elastic_remeasured
    monkeypatch.setattr(Calibration, "far_field", measured)
    old = {k: v for k, v in pickle.loads(pickle.dumps(saved)).items() if k != "elastic"}
    said = []
    older = PileRun(scene, backend="fdm", comm=MPI.COMM_SELF, log=said.append, resume=old)
    assert older.elastic_remeasured and older.elastic == run.elastic
    assert any("does not keep the far field's E" in m for m in said)


def test_a_nudged_rock_differs_by_one_ulp_and_resumes_only_nudged():
    """--nudge: the consolidated rock's coordinates one floating-point step up each, nothing
    else; a checkpoint of a nudged run refuses another nudge by name."""
    scene = PileScene(**SMOKE)
    plain = PileRun(scene, backend="fdm", comm=MPI.COMM_SELF, log=quiet)
    nudged = PileRun(scene, backend="fdm", comm=MPI.COMM_SELF, log=quiet, nudge=1)
    x0 = pickle.loads(plain._rock0).sim.p.x
    x1 = pickle.loads(nudged._rock0).sim.p.x
    assert np.array_equal(x1, np.nextafter(x0, np.inf)) and not np.array_equal(x1, x0)
    assert nudged.info["nudge_ulps"] == 1 and plain.info["nudge_ulps"] == 0
    saved = pickle.loads(pickle.dumps(nudged.state()))
    with pytest.raises(InputError, match=r"nudge=0 \(--nudge\).*nudged by 1 ulps"):
        PileRun(scene, backend="fdm", comm=MPI.COMM_SELF, log=quiet, resume=saved)
