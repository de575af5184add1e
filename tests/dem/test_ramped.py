"""A wall's speed ramp inside the compiled stepping (femdem.dem.ramped): ``Simulation.run(n,
ramp=...)`` against n calls of one step with the wall's speed set before each (how the
all-DEM pile took its ramp before), serial and threaded, through the ramp's end and past it."""

import numpy as np
import pytest

from femdem.dem import LinearLaw, Particles, Plane, Simulation
from femdem.dem.walls import SpeedRamp

D = 1e-3


def column_under_a_platen(parallel):
    """A simple-cubic column on a floor, a platen a hair above its highest grain."""
    g = np.arange(4) * D
    z = np.arange(6) * D + 0.5 * D
    x = np.stack(np.meshgrid(g, g, z, indexing="ij"), -1).reshape(-1, 3)
    rng = np.random.default_rng(4)
    x += rng.uniform(-0.005, 0.005, x.shape) * D  # (not a perfect lattice; no overlap)
    platen = Plane([0, 0, x[:, 2].max() + 0.491 * D], [0, 0, -1], name="platen")
    sim = Simulation(
        Particles(x, 0.49 * D, density=2500.0),
        LinearLaw(kn=1e4, mu=0.5),
        [Plane([0, 0, 0], [0, 0, 1]), platen],
        gravity=(0, 0, -9.81),
        local_damping=0.1,
        parallel=parallel,
    )
    return sim, platen


@pytest.mark.parametrize("parallel", [False, True])
def test_a_ramp_in_one_run_equals_one_call_a_step(parallel):
    runs = []
    for one_by_one in (True, False):
        sim, platen = column_under_a_platen(parallel)
        ramp = SpeedRamp(platen, (0.0, 0.0, -1.0), 0.5, sim.time, 200 * sim.dt)
        if one_by_one:
            for _ in range(350):
                ramp.apply(sim.time)
                sim.run(1)
        else:
            sim.run(350, ramp=ramp)
        runs.append((sim, platen))
    (a, pa), (b, pb) = runs
    assert a.steps == b.steps == 350 and a.rebuilds == b.rebuilds
    for name in ("x", "v", "w", "f"):
        assert np.array_equal(getattr(a.p, name), getattr(b.p, name)), name
    assert pa.velocity.tolist() == pb.velocity.tolist() == [0.0, 0.0, -0.5]
    assert pa.point.tolist() == pb.point.tolist()
    assert a.energy_balance() == b.energy_balance()
    books = a.energy_balance()
    assert books["work_walls"] > 0.1 * books["scale"]  # (the platen pushed the column)
    assert a.rebuilds > 0
