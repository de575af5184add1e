"""A pile run saved part-way and resumed in a fresh PileRun continues bit for bit, on both
far-field back-ends and for the all-DEM reference (the smoke scene; the samples are cached
in results/samples, which the MPI pile test reuses)."""

import pickle

import numpy as np
import pytest
from mpi4py import MPI

from femdem.errors import InputError
from femdem.problems.pile import PileRun, PileScene

SMOKE = dict(scale=2.5, dem_radius=1.6, dem_depth=2.5, chamber_radius=5.0, chamber_height=6.0, depth=0.15,
             velocity=1.5, elastic_edge=7.0, elastic_axes=1)


def quiet(*a, **k):
    pass


@pytest.mark.parametrize("backend", ["fdm", "fem", None])
def test_resumed_pile_run_equals_the_straight_one(backend):
    scene = PileScene(**SMOKE) if backend else PileScene(**{**SMOKE, "chamber_radius": 2.6, "chamber_height": 3.4})
    run = PileRun(scene, backend=backend, comm=MPI.COMM_SELF, log=quiet)
    run.run(records=200, max_steps=1500)
    saved = pickle.dumps(run.state())
    run.run(records=200, max_steps=3000)            # straight on
    again = PileRun(scene, backend=backend, comm=MPI.COMM_SELF, log=quiet, resume=pickle.loads(saved))
    assert again.sim.steps < run.sim.steps
    again.run(records=200, max_steps=3000)
    strip = lambda rows: [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]  # noqa: E731
    assert len(run.rows) > 10 and strip(again.rows) == strip(run.rows)
    assert again.sim.steps == run.sim.steps
    a, b = again.sim.p, run.sim.p
    assert np.array_equal(a.x, b.x) and np.array_equal(a.v, b.v) and np.array_equal(a.w, b.w)
    assert again.energy() == run.energy()
    assert again.pile.force.tolist() == run.pile.force.tolist()


def test_a_checkpoint_of_another_scene_is_refused():
    scene = PileScene(**SMOKE)
    st = {"scene": {**vars(scene), "seed": 1}, "backend": "fdm", "handshake": "layer"}
    with pytest.raises(InputError, match="another run"):
        PileRun(scene, backend="fdm", comm=MPI.COMM_SELF, log=quiet, resume=st)
