"""Energy conservation and the energy ledger."""

import pytest
from scenes import gas_in_box

from femdem.dem import LinearLaw


def test_undamped_elastic_scene_conserves_energy():
    sim = gas_in_box(n_side=4, speed=0.3, seed=1, law=LinearLaw(kn=1e3, mu=0.0), dt=1e-6)
    sim.run(10_000)
    bal = sim.energy_balance()
    total = bal["energy"] - bal["work_gravity"]  # kinetic + strain + gravitational potential
    assert abs(total - bal["E0"]) / bal["E0"] < 1e-4, bal
    assert bal["dissipated"] == 0.0


@pytest.mark.parametrize("kind", ["friction", "restitution", "local_damping", "viscous", "all"])
def test_ledger_accounts_for_dissipation(kind):
    opts = {}
    law_kw = {"kn": 1e3, "mu": 0.0}
    if kind in ("friction", "all"):
        law_kw["mu"] = 0.5
    if kind in ("restitution", "all"):
        law_kw["restitution"] = 0.6
    if kind in ("local_damping", "all"):
        opts["local_damping"] = 0.3
    if kind in ("viscous", "all"):
        opts["viscous_damping"] = 20.0
    sim = gas_in_box(n_side=4, speed=0.3, seed=2, law=LinearLaw(**law_kw), dt=1e-6, **opts)
    sim.run(10_000)
    bal = sim.energy_balance()
    lost = bal["E0"] + bal["work"] - bal["energy"]
    assert lost > 0.05 * bal["E0"], "the scene should lose a visible share of its energy"
    assert abs(bal["dissipated"] - lost) < 0.01 * lost, bal


def test_ledger_with_moving_wall_work():
    """A wall pushed into a frictional packing: its work shows up in the balance."""
    sim = gas_in_box(
        n_side=4, speed=0.05, seed=3, law=LinearLaw(kn=1e3, mu=0.3, restitution=0.5), dt=1e-6
    )
    top = [w for w in sim.walls if w.name == "z1"][0]
    top.velocity[:] = (0.0, 0.0, -0.5)
    sim.run(8000)
    bal = sim.energy_balance()
    assert bal["work_walls"] > 0.5 * bal["E0"]
    assert abs(bal["created"]) < 0.01 * (bal["dissipated"] + bal["work_walls"]), bal


def test_applied_forces_accelerate_and_their_work_is_booked():
    """Loads on two free grains: each gains F t / m of velocity, the ledger books F.v dt, and
    a load on a fixed grain moves nothing and does no work."""
    import numpy as np

    from femdem.dem import FIXED, Particles, Simulation

    p = Particles([[0, 0, 0], [1, 0, 0], [2, 0, 0]], 0.01, density=1000.0, flags=[0, 0, FIXED])
    sim = Simulation(p, LinearLaw(kn=1e3), dt=1e-3)
    F = np.array([[2e-3, -1e-3, 0.5e-3], [0.0, 1e-3, 0.0], [5.0, 5.0, 5.0]])
    p.f_ext[:] = F
    sim.run(100)
    assert np.allclose(p.v[:2], F[:2] / p.m[:2, None] * sim.time, rtol=1e-12)
    assert np.abs(p.v[2]).max() == 0.0
    bal = sim.energy_balance()
    assert bal["work_external"] > 0 and bal["work_external"] == pytest.approx(
        bal["kinetic_translation"], rel=1e-4
    )
    # the ledger's O(1/steps^2) quadrature (measured 2.5e-5)
    assert abs(bal["relative_error"]) < 1e-4


@pytest.mark.parametrize("wall", ["plane", "cylinder"])
def test_servo_wall_work_is_booked_with_the_force_at_both_ends_of_its_moves(wall):
    """A servo wall (its speed set from the force every step, so speed and force changes are
    correlated) squeezes a grain elastically onto a fixed wall: the ledger closes to 5e-6 of
    the wall's work (7e-7 measured). Booked with one end's force (the contact kernel's), it
    was off by the sum of F dv dt / 2: 9.6e-4 here."""
    import numpy as np

    from femdem.dem import Cylinder, Particles, Plane, Servo, Simulation

    R = 1e-3
    if wall == "plane":
        w = Plane([0, 0, 2 * R + 1e-5], [0, 0, -1])
        fixed = Plane([0, 0, 0], [0, 0, 1])
        x = [[0.0, 0.0, R]]
    else:  # a grain between a core (outside) and the servo cylinder (inside)
        w = Cylinder([0, 0, 0], [0, 0, 1], 3 * R + 1e-5, -5 * R, 5 * R)
        fixed = Cylinder([0, 0, 0], [0, 0, 1], R, -5 * R, 5 * R, inside=False)
        x = [[2 * R, 0.0, 0.0]]
    p = Particles(np.array(x), R, density=2000.0)
    sim = Simulation(p, LinearLaw(kn=1e4, mu=0.0), [w, fixed], dt=2e-7)
    # the target as a force: a unit area for the plane, the cylinder's own (lateral) area
    target = 0.05 if wall == "plane" else 0.05 / w.area()
    sim.servos = [Servo(w, target, area=1.0 if wall == "plane" else None, relax=0.3, vmax=0.05)]
    sim.run(20000)
    bal = sim.energy_balance()
    assert bal["work_walls"] > 0 and bal["strain"] > 0 and abs(w.normal_force - 0.05) < 0.01
    assert abs(bal["created"]) < 5e-6 * bal["work_walls"], bal
