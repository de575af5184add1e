"""The stable time step: 0.9 of it stays bounded; above it the engine refuses, and an
override that goes unstable is caught as a blow-up, not left to produce NaNs."""

import numpy as np
import pytest
from mpi4py import MPI
from stepping_scenes import falling_grains, settled_column

from femdem.errors import InputError, InstabilityError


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
    # the Gershgorin bound is below the true limit of
    # a mass on a spring: check it is not absurdly low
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
    with pytest.raises(InstabilityError, match="blow-up|non-finite") as err:
        sim.run(20_000)
    assert np.isfinite(sim.p.x).all()
    # the message names the grain that went first, where, and the likely cause with its fix
    fastest = int(sim.p.ids[np.argmax(np.linalg.norm(sim.p.v, axis=1))])
    assert f"first grain id {fastest} at (" in str(err.value)
    assert "likely cause the step" in str(err.value) and "lower 'dt'" in str(err.value)


def test_automatic_step_follows_the_stiffening_network():
    def fall(safety):
        sim = falling_grains(dt="auto", local_damping=0.7, safety=safety)
        first = sim.dt
        assert sim.auto_dt and first == pytest.approx(safety * sim._lone_contact_dt())
        steps = []
        while sim.time < 0.08:
            sim.run(2000)
            steps.append(sim.dt)
        bal = sim.energy_balance()
        return sim, first, min(steps), bal["created"] / bal["scale"]

    sim, first, smallest, err = fall(0.8)
    assert sim.contact_count() > 5  # the grains have landed on each other
    assert sim.dt_changes >= 3 and smallest < 0.8 * first
    assert sim.dt == pytest.approx(sim.safety * sim.dt_stable)
    # the books close across the changes, and to the scheme's own order: half the safety
    # factor, less than 0.6 of the error (the impacts' leapfrog error, as with a fixed step)
    _, _, _, err_half = fall(0.4)
    assert abs(err) < 2e-3 and abs(err_half) < 0.6 * abs(err)
    # the same fall at the first automatic step, fixed: stopped when the network outgrows it
    fixed = falling_grains(dt=first, local_damping=0.7)
    with pytest.raises(InstabilityError, match="stable step fell"):
        fixed.run(20_000)


def test_automatic_step_is_refused_by_the_coupling():
    from femdem.coupling import Coupling, Overlap, box_core

    sim = falling_grains(dt="auto")
    with pytest.raises(InputError, match="automatic"):
        Coupling(
            sim,
            object(),
            Overlap(box_core([0, 0, 0], [1, 1, 1]), thickness=1e-3),
            comm=MPI.COMM_SELF,
        )
    with pytest.raises(InputError, match="'auto'"):
        sim.set_dt("fast")
