"""The stable time step: 0.9 of it stays bounded; above it the engine refuses, and an
override that goes unstable is caught as a blow-up, not left to produce NaNs."""

import numpy as np
import pytest

from femdem.dem import LinearLaw, Particles, Plane, Simulation
from femdem.errors import InputError, InstabilityError


def settled_column(n_side=4, layers=6, **options):
    """A simple-cubic column of touching spheres on a floor, loaded by gravity."""
    d = 1e-3
    g = np.arange(n_side) * d
    z = np.arange(layers) * d + 0.5 * d
    x = np.stack(np.meshgrid(g, g, z, indexing="ij"), -1).reshape(-1, 3)
    p = Particles(x, 0.5 * d, density=2500.0)
    law = LinearLaw(kn=1e4, mu=0.5)
    return Simulation(p, law, [Plane([0, 0, 0], [0, 0, 1])], gravity=(0, 0, -9.81), **options)


def test_step_at_0p9_of_critical_stays_bounded():
    probe = settled_column()
    sim = settled_column(dt=0.9 * probe.dt_stable)
    sim.run(10_000)
    bal = sim.energy_balance()
    assert np.isfinite(sim.p.x).all()
    # bounded: no energy appears from nowhere (the ledger's own O(dt^2) error near the
    # critical step is a few per mille here)
    assert bal["created"] < 0.02 * bal["scale"], bal
    assert bal["kinetic_translation"] < bal["scale"]
    # the Gershgorin bound is below the true limit of a mass on a spring: check it is not absurdly low
    m, k = sim.p.m[0], 1e4
    assert probe.dt_stable > 0.1 * 2 * np.sqrt(m / k)


def test_step_above_critical_is_refused_with_the_stable_value():
    probe = settled_column()
    with pytest.raises(InputError, match="exceeds the stable step") as err:
        settled_column(dt=1.1 * probe.dt_stable)
    assert f"{probe.dt_stable:.4g}" in str(err.value)


def test_unstable_override_is_stopped_before_nans():
    probe = settled_column()
    sim = settled_column(dt=4.0 * probe.dt_stable, allow_unstable_dt=True)
    with pytest.raises(InstabilityError, match="blow-up|non-finite"):
        sim.run(20_000)
    assert np.isfinite(sim.p.x).all()
