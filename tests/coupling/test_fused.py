"""The layer handshake's compiled loop (femdem.coupling.fused) against its Python steps, the
reference: the smoke pile jacked both ways, with either far field, through list rebuilds,
records and the ramp (whose speed changes at every continuum step), ends with the same grains,
forces and books to the bit, serial and threaded. And a ramp's steps taken in one call give
the bits of one call a step, as the pile took them before."""

import pickle

import numpy as np
import pytest
from mpi4py import MPI

from femdem.coupling.fused import pairwise_sum
from femdem.dem.walls import SpeedRamp
from femdem.problems.pile import SMOKE, PileRun, PileScene


def quiet(*a, **k):
    pass


def test_pairwise_sum_is_numpys_to_the_bit():
    rng = np.random.default_rng(3)
    for n in [*range(0, 300), 383, 1000, 1027, 4099]:
        a = rng.standard_normal((n, 3)) * 10.0 ** rng.integers(-8, 8, (n, 3))
        assert pairwise_sum(a) == np.sum(a), n
        assert pairwise_sum(a[:, 0].copy()) == np.sum(a[:, 0]), n


@pytest.fixture(scope="module", params=["fem", "fdm"])
def start(request):
    """A far field's name and the smoke pile's run state before the jacking (built once)."""
    run = PileRun(PileScene(**SMOKE), backend=request.param, comm=MPI.COMM_SELF, log=quiet)
    return request.param, pickle.dumps(run.state())


def jacked(start, compiled, parallel, steps=6000):
    backend, state = start
    scene = PileScene(**SMOKE)
    run = PileRun(scene, backend=backend, comm=MPI.COMM_SELF, log=quiet, resume=pickle.loads(state))
    run.sim.use_threads(parallel=parallel)
    run.cp.compiled = compiled
    calls = []
    if compiled:  # (count the loop's calls of many continuum steps: past the ramp)
        scheme = run.cp.scheme
        inner = scheme.run_compiled

        def counted(cs, total, until=None, ramp=None):
            calls.append((total, ramp is not None))
            return inner(cs, total, until, ramp)

        scheme.run_compiled = counted
    run.run(records=200, max_steps=steps)
    run.calls = calls
    return run


@pytest.mark.parametrize("parallel", [False, True])
def test_the_compiled_layer_loop_equals_the_python_steps(start, parallel):
    ref, new = jacked(start, False, parallel), jacked(start, True, parallel)
    # calls of many steps (from record to record), in the pile's ramp and past it
    ramped = [n for n, r in new.calls if r]
    assert len(ramped) > 5 and min(ramped) > 10
    assert sum(n > 10 and not r for n, r in new.calls) > 5
    assert ref.sim.parallel == new.sim.parallel == parallel
    assert new.sim.rebuilds == ref.sim.rebuilds > 2  # (the loop went back to Python for them)
    assert new.sim.steps == ref.sim.steps and new.cp.steps == ref.cp.steps
    strip = lambda rows: [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]  # noqa: E731
    assert len(ref.rows) > 10 and strip(new.rows) == strip(ref.rows)
    a, b = new.sim.p, ref.sim.p
    assert np.array_equal(a.x, b.x) and np.array_equal(a.v, b.v) and np.array_equal(a.f, b.f)
    assert np.array_equal(new.cp.uS, ref.cp.uS) and np.array_equal(new.cp.vS, ref.cp.vS)
    assert new.cp.W_point == ref.cp.W_point and new.cp.time == ref.cp.time
    assert new.cont.energy() == ref.cont.energy()
    assert new.energy() == ref.energy()
    assert new.pile.force.tolist() == ref.pile.force.tolist()
    # and the Python steps were not what the compiled run took
    assert new.sim.timers["continuum"] > 0 and ref.sim.timers["continuum"] > 0


@pytest.mark.parametrize("compiled", [False, True])
def test_a_ramp_taken_in_one_call_equals_one_call_a_step(start, compiled):
    """Coupling.run(n, ramp=...) against n calls of one step with the wall's speed set before
    each (how the pile took its ramp before), in the Python steps and the compiled loop."""
    if start[0] != "fem":
        pytest.skip("one far field is enough: the ramp is the DEM's side")
    runs = []
    for one_by_one in (True, False):
        backend, state = start
        run = PileRun(
            PileScene(**SMOKE),
            backend=backend,
            comm=MPI.COMM_SELF,
            log=quiet,
            resume=pickle.loads(state),
        )
        run.cp.compiled = compiled
        sc = run.scene
        ramp = SpeedRamp(
            run.pile,
            (0.0, 0.0, -1.0),
            sc.velocity,
            run.t_jack0,
            2.0 * sc.ramp * sc.diameter / sc.velocity,
        )
        ramp.apply(run.sim.time)
        run.cp.run(1)  # (the first step sets the shell's reference forces)
        if one_by_one:
            for _ in range(300):
                ramp.apply(run.sim.time)
                run.cp.run(1)
        else:
            ramp.apply(run.sim.time)
            assert run.cp.run(300, ramp=ramp) == 300
        runs.append(run)
    a, b = runs
    assert a.sim.steps == b.sim.steps and a.sim.rebuilds == b.sim.rebuilds > 0
    assert np.array_equal(a.sim.p.x, b.sim.p.x) and np.array_equal(a.sim.p.v, b.sim.p.v)
    assert a.pile.velocity.tolist() == b.pile.velocity.tolist()
    assert 0 < -a.pile.velocity[2] < sc.velocity  # (still ramping: every step changed it)
    assert a.sim.energy_balance() == b.sim.energy_balance()
    assert a.cp.W_point == b.cp.W_point and a.cont.energy() == b.cont.energy()


def test_the_loop_reads_the_stepping_arguments_it_names(start):
    """The loop indexes the DEM stepping's arguments by the template's parameter names: the
    call Simulation.compiled_call makes holds the named arrays there."""
    from femdem.coupling import fused

    run = PileRun(
        PileScene(**SMOKE),
        backend=start[0],
        comm=MPI.COMM_SELF,
        log=quiet,
        resume=pickle.loads(start[1]),
    )
    call = run.sim.compiled_call(1)
    assert len(call.args) == len(fused.DEM_ARGS) == 46
    p = run.sim.p
    for name, arr in (("x", p.x), ("v", p.v), ("f", p.f), ("fext", p.f_ext)):
        assert call.args[fused.DEM_ARGS.index(name)] is arr
    assert call.args[fused.DEM_ARGS.index("scal")] is call.scal
    assert call.args[fused.DEM_ARGS.index("clock")] is call.clock
    assert call.args[fused.DEM_ARGS.index("wvel")] is call.wv
