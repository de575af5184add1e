"""Bad input gets a clear error naming the parameter and the fix, before any stepping."""

import numpy as np
import pytest

from femdem.dem import Cylinder, HertzMindlinLaw, LinearLaw, Particles, Plane, Simulation
from femdem.errors import InputError


@pytest.mark.parametrize("radius", [0.0, -1e-3])
def test_non_positive_radius(radius):
    with pytest.raises(InputError, match=r"'radii' must be > 0; particle 1"):
        Particles([[0, 0, 0], [1, 0, 0]], [1e-3, radius])


def test_nan_positions():
    with pytest.raises(InputError, match=r"'positions' holds NaN.*index \[2\]"):
        Particles([[0, 0, 0], [1, 0, 0], [np.nan, 0, 0]], 1e-3)


def test_particle_overlapping_a_wall_at_start():
    p = Particles([[0, 0, 0.5e-3], [0, 0, 5e-3]], 1e-3)
    with pytest.raises(InputError, match=r"particle 0 .* overlaps wall 'floor'"):
        Simulation(p, LinearLaw(kn=1e3), [Plane([0, 0, 0], [0, 0, 1], name="floor")], dt=1e-6)


def test_particle_outside_a_cylinder_it_should_be_inside():
    p = Particles([[0, 0, 0], [5e-3, 0, 0]], 1e-3)
    with pytest.raises(InputError, match=r"particle 1 .* overlaps wall 'cyl'"):
        Simulation(
            p, LinearLaw(kn=1e3), [Cylinder([0, 0, 0], [0, 0, 1], 3e-3, -1, 1, name="cyl")], dt=1e-6
        )


def test_walls_overlapping_each_other():
    p = Particles([[0, 0, 1e-3]], 1e-3)
    walls = [Plane([0, 0, 0], [0, 0, 1], name="a"), Plane([0, 0, 1e-3], [0, 0, -1], name="b")]
    with pytest.raises(InputError, match="overlaps wall|face each other"):
        Simulation(p, LinearLaw(kn=1e3), walls, dt=1e-6)


def test_unknown_parameter_names():
    with pytest.raises(InputError, match=r"unknown parameter 'kappaa'.*Did you mean 'kappa'"):
        LinearLaw(kn=1e3, kappaa=2.0)
    with pytest.raises(InputError, match=r"unknown parameter 'restitutoin'"):
        HertzMindlinLaw(E=1e9, restitutoin=0.5)
    p = Particles([[0, 0, 0]], 1e-3)
    with pytest.raises(InputError, match=r"unknown parameter 'local_dampnig'.*'local_damping'"):
        Simulation(p, LinearLaw(kn=1e3), dt=1e-6, local_dampnig=0.7)
    with pytest.raises(InputError, match=r"wall material: unknown parameter 'friction'"):
        Simulation(
            p,
            LinearLaw(kn=1e3),
            [Plane([0, 0, -1], [0, 0, 1], material={"friction": 0.1})],
            dt=1e-6,
        )


def test_bad_law_values():
    with pytest.raises(InputError, match="exactly one of 'kn'"):
        LinearLaw(kn=1e3, E_mod=1e9)
    with pytest.raises(InputError, match="'restitution' must lie in"):
        LinearLaw(kn=1e3, restitution=1.5)
    with pytest.raises(InputError, match="'mu' must be >= 0"):
        LinearLaw(kn=1e3, mu=-0.1)
