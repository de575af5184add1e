"""The body-of-revolution wall (the cone-ended pile): contact geometry against the Python
signed distance, one contact at the cone-shaft edge, tip and shaft forces, the linear wall
stiffness from E_mod, putting a wall into a running scene, and the energy ledger."""

import math

import numpy as np
import pytest

from femdem.dem import LinearLaw, Particles, Simulation
from femdem.dem.walls import cone_pile, revolution_contact
from femdem.errors import InputError

D = 1e-3
E_PILE = 2.5e9


def _law():
    return LinearLaw(E_mod=1e8, kappa=2.0, mu=0.0)


def test_kernel_overlap_equals_python_signed_distance():
    pile = cone_pile(D, 0.0, apex_angle=60.0)
    g, wv = pile.geometry(), np.zeros(3)
    rng = np.random.default_rng(3)
    x = rng.uniform([-1e-3, -1e-3, -0.5e-3], [1e-3, 1e-3, 2e-3], size=(400, 3))
    r = 0.1e-3
    over = np.array([revolution_contact(g, wv, *p, r)[0] for p in x])
    assert np.allclose(over, r - pile.signed_distance(x), rtol=0, atol=1e-15)
    # the normal points from the particle to the nearest surface point (outside points)
    for p in x[:50]:
        delta, n0, n1, n2 = revolution_contact(g, wv, *p, r)[:4]
        d = r - delta
        if d > 1e-6:
            q = p + d * np.array([n0, n1, n2])
            assert abs(pile.signed_distance(q[None])[0]) < 1e-12


def test_cone_geometry():
    pile = cone_pile(D, 0.0, apex_angle=60.0)
    assert pile.cone_height == pytest.approx(0.5 * D / math.tan(math.radians(30.0)))
    # on the cone half-way up, on the shaft, below the apex
    h = pile.cone_height
    pts = np.array([[0.25 * D, 0, 0.5 * h], [0.5 * D, 0, 3 * D], [0, 0, 0.0]])
    assert np.allclose(pile.signed_distance(pts), 0.0, atol=1e-15)


def _one_grain(x, r=0.1e-3, v=(0, 0, 0)):
    p = Particles(
        np.array([x], float), np.array([r]), density=2556.0, velocities=np.array([v], float)
    )
    return p


def test_shaft_contact_force_is_linear_with_pile_E():
    r, delta = 0.1e-3, 1e-6
    pile = cone_pile(D, 0.0, material={"E_mod": E_PILE, "kappa": 1.0, "mu": 0.2})
    p = _one_grain([0.5 * D + r - delta, 0.0, 2 * D], r)
    sim = Simulation(p, _law(), [pile], dt=1e-9, initial_wall_overlap=0.1)
    sim.step()
    kn = math.pi * E_PILE * r
    # the grain pushes the shaft inwards
    assert pile.force[0] == pytest.approx(-kn * delta, rel=1e-9)
    assert np.allclose(pile.tip_force, 0.0) and np.allclose(pile.shaft_force, pile.force)
    assert pile.contacts == 1


def test_tip_force_below_the_apex():
    r, delta = 0.1e-3, 2e-6
    pile = cone_pile(D, 0.0, material={"E_mod": E_PILE})
    p = _one_grain([0.0, 0.0, -r + delta], r)
    sim = Simulation(p, _law(), [pile], dt=1e-9, initial_wall_overlap=0.1)
    sim.step()
    assert pile.force[2] == pytest.approx(math.pi * E_PILE * r * delta, rel=1e-9)
    assert np.allclose(pile.tip_force, pile.force) and np.allclose(pile.shaft_force, 0.0)


def test_one_contact_round_the_shoulder():
    """A grain at constant distance from the cone-shaft edge, taken round it: one contact
    and the same force magnitude everywhere, its direction turning smoothly."""
    r, delta = 0.1e-3, 1e-6
    pile = cone_pile(D, 0.0, material={"E_mod": E_PILE})
    h, R = pile.cone_height, 0.5 * D
    forces = []
    # angles between the cone's outward normal (-60 deg from horizontal... ) and the shaft's (0)
    for a in np.linspace(-math.radians(30.0), 0.0, 7):
        x = [R + (r - delta) * math.cos(a), 0.0, h + (r - delta) * math.sin(a)]
        sim = Simulation(_one_grain(x, r), _law(), [pile], dt=1e-9, initial_wall_overlap=0.1)
        sim.step()
        assert pile.contacts == 1
        forces.append(pile.force.copy())
    mags = np.linalg.norm(forces, axis=1)
    assert np.allclose(mags, mags[0], rtol=1e-9)
    assert mags[0] == pytest.approx(math.pi * E_PILE * r * delta, rel=1e-9)


def test_a_grain_past_the_pile_head_meets_a_flat_cap():
    """The profile is closed to the axis: a grain above the head, inside the shaft radius,
    is outside the body (an open end counted it inside, and a grain thrown up along a
    shaft was fired back at km/s), and touching the head it is pushed up, not sideways."""
    r, delta, L = 0.1e-3, 1e-6, 3 * D
    pile = cone_pile(D, 0.0, length=L, material={"E_mod": E_PILE})
    assert np.allclose(pile.profile[-1], [0.0, L])
    above = np.array(
        [[0.2 * D, 0.0, L + 2 * r], [0.0, 0.0, L + 1.5 * r], [0.45 * D, 0.1 * D, L + 1.1 * r]]
    )
    assert np.all(pile.signed_distance(above) > r)
    g, wv = pile.geometry(), np.zeros(3)
    assert all(revolution_contact(g, wv, *q, r)[0] < 0 for q in above)
    p = _one_grain([0.2 * D, 0.0, L + r - delta], r)
    sim = Simulation(p, _law(), [pile], dt=1e-9, initial_wall_overlap=0.1)
    sim.step()
    # pushes the head down
    assert pile.force[2] == pytest.approx(-math.pi * E_PILE * r * delta, rel=1e-9)
    assert abs(pile.force[0]) < 1e-12 * abs(pile.force[2])
    assert np.allclose(pile.shaft_force, pile.force)


def test_open_profiles_are_closed_and_the_tip_count_follows():
    from femdem.dem.walls import MAX_VERTICES, Revolution

    ring = Revolution([0, 0, 0], [0, 0, 1], [(0.5e-3, 0.0), (0.5e-3, 1e-3)], n_tip=1)
    assert np.allclose(ring.profile, [(0, 0), (0.5e-3, 0), (0.5e-3, 1e-3), (0, 1e-3)])
    assert ring.n_tip == 2  # the bottom cap joins the tip
    assert ring.signed_distance(np.array([[0.0, 0.0, 0.5e-3]]))[0] == pytest.approx(-0.5e-3)
    prof = [(k * 1e-4 + 1e-4, k * 1e-4) for k in range(MAX_VERTICES - 1)]
    with pytest.raises(InputError, match="closed to the axis"):
        Revolution([0, 0, 0], [0, 0, 1], prof)


def test_add_wall_refuses_a_pile_inside_grains():
    x = np.array([[0.0, 0.0, 0.0], [0.3e-3, 0.0, 0.0], [2e-3, 0.0, 0.0]])
    p = Particles(x, np.full(3, 0.1e-3), density=2556.0)
    sim = Simulation(p, _law(), dt=1e-8)
    with pytest.raises(InputError, match=r"overlaps wall 'pile' by .*2 particles"):
        sim.add_wall(cone_pile(D, -0.5e-3))
    assert len(sim.walls) == 0
    pile = cone_pile(D, 0.15e-3)
    sim.add_wall(pile)
    assert sim.walls == [pile]
    with pytest.raises(InputError, match="already"):
        sim.add_wall(pile)


def _jack(dt):
    rng = np.random.default_rng(0)
    g = np.stack(np.meshgrid(*[np.arange(4) * 0.21e-3] * 3, indexing="ij"), -1).reshape(-1, 3)
    x = g - g.mean(axis=0) + rng.normal(scale=2e-6, size=g.shape)
    x[:, 2] -= x[:, 2].max() + 0.15e-3
    p = Particles(x, np.full(len(x), 0.1e-3), density=2556.0)
    law = LinearLaw(E_mod=1e8, kappa=2.0, mu=0.5, restitution=0.5)
    sim = Simulation(p, law, local_damping=0.0, dt=dt)
    pile = cone_pile(
        0.4e-3, -0.03e-3, velocity=(0, 0, -4.0), material={"E_mod": 1e9, "kappa": 1.0, "mu": 0.2}
    )
    sim.add_wall(pile)
    sim.run(int(round(8e-5 / dt)))
    bal = sim.energy_balance()
    assert bal["work_walls"] > 1e-7  # the pile has pushed grains
    return bal["created"] / bal["work_walls"]


def test_pile_into_grains_closes_the_ledger():
    """A pile jacked at 4 m/s into a cluster of grains: the pile's work equals kinetic +
    strain + dissipated energy, to an error of first order in dt (the impacts start
    within a step; a moving plane does the same)."""
    e1, e2 = _jack(2e-8), _jack(1e-8)
    assert abs(e1) < 5e-3
    assert abs(e2) < 0.6 * abs(e1)
