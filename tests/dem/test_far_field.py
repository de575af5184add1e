"""Far-field interaction of the soft-rock model (LinearLaw ``g_a``): two grains at a range
of gaps; the force switches on at gap = g_a, is kn (g_a - gap) inside it, never tensile,
and the neighbour search reaches it only when g_a > 0."""

import numpy as np
import pytest

from femdem.dem import LinearLaw, Particles, Simulation

R, KN, GA = 1e-3, 1e5, 2e-4


def pair_force(gap, law, vn=0.0):
    """Normal force (compression positive) on the second of two grains ``gap`` apart after one
    step, the first moving towards (vn < 0) or away from it."""
    x = np.array([[0.0, 0.0, 0.0], [2 * R + gap, 0.0, 0.0]])
    p = Particles(x, R, density=2000.0, velocities=[[-vn, 0, 0], [0, 0, 0]])
    sim = Simulation(p, law, dt=1e-7, skin=0.1 * R)
    sim.step()
    return float(p.f[p.index_of([1])[0], 0])


@pytest.mark.parametrize("gap", [-1e-4, 0.0, 0.5 * GA, 0.999 * GA, 1.001 * GA, 2 * GA])
def test_force_switches_on_at_the_activation_gap(gap):
    f = pair_force(gap, LinearLaw(kn=KN, mu=0.5, g_a=GA))
    expected = KN * max(GA - gap, 0.0)
    assert f == pytest.approx(expected, rel=1e-6, abs=1e-12)


def test_never_tensile_even_with_a_dashpot():
    law = LinearLaw(kn=KN, mu=0.5, g_a=GA, gamma_n=1e6)
    assert pair_force(0.9 * GA, law, vn=5.0) >= 0.0  # separating fast: the dashpot would pull
    assert pair_force(0.9 * GA, law, vn=-5.0) > KN * 0.1 * GA  # approaching: spring plus dashpot


def test_search_reach_grows_only_with_g_a():
    assert LinearLaw(kn=KN).interaction_range == 0.0
    assert LinearLaw(kn=KN, g_a=GA).interaction_range == GA
    # no far field: a gap carries nothing
    assert pair_force(0.5 * GA, LinearLaw(kn=KN, mu=0.5)) == 0.0


def wall_force(gap, wall_gap, wall="plane"):
    """Normal force on a grain at rest ``gap`` (m) from a plane or inside a cylinder with
    the activation gap ``wall_gap``, after one step."""
    from femdem.dem import Cylinder, Plane

    if wall == "plane":
        w = Plane([0, 0, 0], [1, 0, 0], gap=wall_gap)
        x = [[R + gap, 0.0, 0.0]]
    else:
        w = Cylinder([0, 0, 0], [0, 0, 1], 10 * R, -5 * R, 5 * R, gap=wall_gap)
        x = [[10 * R - R - gap, 0.0, 0.0]]
    p = Particles(np.array(x), R, density=2000.0)
    sim = Simulation(
        p, LinearLaw(kn=KN, mu=0.0), [w], dt=1e-7, skin=0.1 * R, initial_wall_overlap=1.0
    )
    sim.step()
    return abs(float(p.f[0, 0])), w


@pytest.mark.parametrize("wall", ["plane", "cylinder"])
@pytest.mark.parametrize("gap", [-1e-4, 0.0, 0.5 * GA, 0.999 * GA, 1.001 * GA, 3 * GA])
def test_wall_activation_gap(gap, wall):
    f, w = wall_force(gap, GA, wall)
    assert f == pytest.approx(KN * max(GA - gap, 0.0), rel=1e-6, abs=1e-12)
    assert w.normal_force == pytest.approx(KN * max(GA - gap, 0.0), rel=1e-6, abs=1e-12)
    f0, _ = wall_force(gap, 0.0, wall)  # without the gap: touch only
    assert f0 == pytest.approx(KN * max(-gap, 0.0), rel=1e-6, abs=1e-12)


def test_wall_gap_counts_in_the_stable_step():
    from femdem.dem import Plane

    p = Particles(np.array([[R + 0.5 * GA, 0, 0]]), R, density=2000.0)
    far = Simulation(
        p,
        LinearLaw(kn=KN, mu=0.0),
        [Plane([0, 0, 0], [1, 0, 0], gap=GA)],
        skin=0.01 * R,
        initial_wall_overlap=1.0,
    ).stable_dt()
    p = Particles(np.array([[R + 0.5 * GA, 0, 0]]), R, density=2000.0)
    none = Simulation(
        p, LinearLaw(kn=KN, mu=0.0), [Plane([0, 0, 0], [1, 0, 0])], skin=0.01 * R, dt=1e-7
    ).stable_dt()
    assert np.isfinite(far) and not np.isfinite(none)
