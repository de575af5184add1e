"""The far field's elastic constants come from small-strain tests on the rock at rest: the smoke
pile's cube held at p0 until it no longer creeps, then strained by 2e-4 in compression and in
extension, gives the same Poisson's ratio both ways (an elastic response). Tested as soon as its
stresses were within 1 % of p0, the paper scene's cube still crept laterally by as much as the
test's own lateral strain, and the two signs gave nu = -0.09 and +0.13."""

import copy

import numpy as np
import pytest

from femdem.numba_setup import configure
from femdem.problems.calibration import settle_at_rest, small_strain_test
from femdem.problems.element_tests import TriaxialCell, rock_sample
from femdem.problems.pile_scene import SMOKE, PileScene


@pytest.fixture(scope="module")
def cube_at_rest():
    configure(threads=1)
    scene = PileScene(**SMOKE)
    edge = scene.elastic_edge * scene.d50
    cell = TriaxialCell(
        rock_sample(scene.rock, [edge] * 3, porosity=scene.porosity, seed=scene.seed),
        scene.rock,
        local_damping=0.7,
    )
    cell.consolidate(scene.p0)
    steps = settle_at_rest(cell, scene.p0, tol=5e-8)
    return scene, cell, steps


def test_the_cube_at_rest_no_longer_creeps(cube_at_rest):
    scene, cell, steps = cube_at_rest
    assert steps > 500  # (consolidated to 1 % of p0, it was not at rest yet)
    held = copy.deepcopy(cell)
    held.set_reference()
    held.sim.run(2000)  # still under servo at p0 on every axis
    assert np.max(np.abs(held.strains())) < 2e-7  # 1e-3 of the test's strain


@pytest.mark.parametrize("axis", [2, 0])
def test_compression_and_extension_give_the_same_poisson_ratio(cube_at_rest, axis):
    scene, cell, _ = cube_at_rest
    E_c, nu_c = small_strain_test(copy.deepcopy(cell), axis, scene.p0, 2e-4)
    E_e, nu_e = small_strain_test(copy.deepcopy(cell), axis, scene.p0, -2e-4)
    assert 0.0 < nu_c < 0.5 and 0.0 < nu_e < 0.5
    assert abs(nu_c - nu_e) < 0.02, (nu_c, nu_e)
    # extension opens the unbonded contacts, which push only: a softer but not a different rock
    assert 0.6 * E_c < E_e < E_c
