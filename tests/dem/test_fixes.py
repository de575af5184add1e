"""Fixes (femdem.dem.fixes): a dead load pushes its grains, moves with them and books its
work; a fix of a kind defined here alone, stepped in Python after every step, acts as its
hook says; servos are fixes that a removed wall takes with it."""

import pickle

import numpy as np
import pytest
from stepping_scenes import settled_column

from femdem.dem import Cylinder, DeadLoad, Fix, LinearLaw, Particles, Plane, Servo, Simulation
from femdem.errors import InputError

D, RHO = 1e-3, 2500.0


def free_grains(n=4):
    """Grains far apart, nothing touching: each one moves only as its forces say."""
    x = np.c_[np.arange(n) * 5 * D, np.zeros(n), np.zeros(n)]
    return Simulation(Particles(x, 0.5 * D, density=RHO), LinearLaw(kn=1e4, mu=0.3), dt=1e-5)


def test_a_dead_load_accelerates_its_grains_and_its_work_is_in_the_ledger():
    sim = free_grains()
    m = sim.p.m[0]
    load = DeadLoad([2, 0], [[0.0, 0.0, -2e-4], [1e-4, 0.0, 0.0]], name="push")
    sim.add_fix(load)
    assert sim.fixes == [load] and sim.servos == []
    sim.run(400)
    v = sim.p.v[np.argsort(sim.p.ids)]
    t = 400 * sim.dt
    # a constant force: the velocity grows by F dt / m a step, to roundoff
    np.testing.assert_allclose(v[0], [1e-4 * t / m, 0, 0], rtol=1e-12)
    np.testing.assert_allclose(v[2], [0, 0, -2e-4 * t / m], rtol=1e-12)
    assert np.all(v[[1, 3]] == 0.0)
    bal = sim.energy_balance()
    assert abs(bal["created"]) < 1e-12 * bal["scale"]
    sim.remove_fix(load)
    assert not sim.p.f_ext.any() and sim.fixes == []


def test_a_dead_load_moves_with_its_grains_through_a_reorder_and_a_restart():
    sim = free_grains(8)
    sim.add_fix(DeadLoad([5], [0.0, 1e-3, 0.0]))
    sim.p.x[:] = sim.p.x[::-1].copy()  # (so that the cell order differs from the row order)
    sim.rebuild_list(reorder=True)
    row = int(np.flatnonzero(sim.p.ids == 5)[0])
    assert row != 5 and np.array_equal(sim.p.f_ext[row], [0.0, 1e-3, 0.0])
    back = pickle.loads(pickle.dumps(sim))
    sim.run(50)
    back.run(50)
    assert np.array_equal(back.p.x, sim.p.x) and len(back.fixes) == 1


def test_a_dead_load_is_refused_by_name_on_grains_not_in_the_scene():
    sim = free_grains()
    with pytest.raises(InputError, match=r"DeadLoad 'top': grain ids \[7\] are not in the scene"):
        sim.add_fix(DeadLoad([1, 7], [0.0, 0.0, -1.0], name="top"))
    with pytest.raises(InputError, match="holds a grain twice"):
        DeadLoad([1, 1], [0.0, 0.0, -1.0])
    with pytest.raises(InputError, match="forces"):
        DeadLoad([1, 2], [[0.0, 0.0, np.nan], [0.0, 0.0, 1.0]])
    with pytest.raises(InputError, match="expected a femdem.dem.fixes.Fix"):
        sim.add_fix(object())
    assert not sim.p.f_ext.any() and sim.fixes == []  # (nothing was half applied)


class Ramp(Fix):
    """A force on one grain that grows with time, F = rate * t (N), set after every step for
    the next: a kind of fix defined in this module alone."""

    name = "ramp"
    between_steps = True

    def __init__(self, grain, rate):
        self.grain, self.rate = grain, np.asarray(rate, float)

    def end_of_step(self, sim):
        sim.p.f_ext[np.flatnonzero(sim.p.ids == self.grain)[0]] = self.rate * sim.time


def test_a_fix_of_ones_own_is_called_after_every_step_as_its_hook_says():
    sim = free_grains()
    sim.add_fix(Ramp(1, [0.0, 0.0, 3.0]))
    n = 300
    sim.run(n)
    assert sim.steps == n
    # v_n = sum over steps k of F(t_k) dt / m, with F(t_0) = 0 and F(t_k) = rate k dt after
    dt, m = sim.dt, sim.p.m[0]
    expected = 3.0 * dt * dt * np.arange(n).sum() / m
    got = sim.p.v[np.argsort(sim.p.ids)][1, 2]
    assert got == pytest.approx(expected, rel=1e-12)


def test_servos_are_fixes_and_a_removed_wall_takes_its_servo_out():
    sim = settled_column()
    cyl = Cylinder([0.0015, 0.0015, 0], [0, 0, 1], 0.004, 0.0, 0.01, inside=True, name="cell")
    sim.add_wall(cyl, tol=1.0)
    servo = Servo(cyl, 50.0, relax=0.1, vmax=0.05)
    sim.servos = [servo]
    assert sim.fixes == [servo] and sim.servos == [servo]
    load = DeadLoad([0], [0.0, 0.0, -1e-4])
    sim.add_fix(load)
    sim.run(20)
    sim.remove_wall(cyl)
    assert sim.fixes == [load] and sim.servos == []
    with pytest.raises(InputError, match="is not in the scene"):
        sim.add_fix(Servo(Plane([0, 0, 1.0], [0, 0, -1]), 1.0, area=1.0))
    with pytest.raises(InputError, match="other fixes go in 'fixes'"):
        Simulation(sim.p, sim.law, servos=[load])
