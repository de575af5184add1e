"""Chung & Ooi (2011) tests 1-8 against their closed-form answers (docs/theory.md, section 1).

Normal impacts (1-3): Hertz peak force, contact time and restitution within 1 %.
Oblique impacts (4, 5, 6, 8): rigid-body sliding-regime formulas within 2 %, at points in
gross sliding (the formulas ignore the tangential compliance; near the stick-slip
transition the Mindlin spring's build-up time shows, see cases/chung_ooi.py).
Test 7: exact mirror symmetry.
"""

import numpy as np
import pytest

from femdem.reference import chung_ooi as co


@pytest.mark.parametrize(
    "test,material,published",
    [
        (co.test1, "glass", 10.70e3),
        (co.test1, "limestone", 7.108e3),  # two spheres
        (co.test2, "al_alloy", 11.37e3),
        (co.test2, "mg_alloy", 7.233e3),  # sphere on a rigid plane
    ],
)
def test_1_2_normal_impact(test, material, published):
    r = test(material)
    # the formula gives the paper's figure
    assert r["peak_force"][1] == pytest.approx(published, rel=2e-3)
    for key in ("peak_force", "contact_time", "restitution"):
        assert co.rel_err(r[key]) < 0.01, (key, r[key])


@pytest.mark.parametrize("material", ["al_oxide", "cast_iron"])
@pytest.mark.parametrize("e", [0.0, 0.25, 0.5, 0.75, 0.9, 1.0])
def test_3_restitution(material, e):
    got, want = co.test3(material, e)["restitution"]
    if e == 0.0:
        assert abs(got) < 0.01
    else:
        assert got == pytest.approx(want, rel=0.01)


@pytest.mark.parametrize("angle", [40.0, 50.0, 60.0, 70.0, 80.0])
def test_4_oblique_impact_sliding(angle):
    r = co.test4(angle)
    assert r["sliding"]
    assert co.rel_err(r["tangential_restitution"]) < 0.02, r


@pytest.mark.parametrize("material", ["steel", "polyethylene"])
@pytest.mark.parametrize("psi1", [10.0, 14.0, 20.0])
def test_5_oblique_small_sphere(material, psi1):
    r = co.test5(material, psi1)
    assert r["sliding"]
    assert co.rel_err(r["psi2"]) < 0.02, r


@pytest.mark.parametrize("material", ["al_alloy_6", "nylon"])
@pytest.mark.parametrize("Vt", [1.0, 2.0, 4.0])
def test_6_impact_with_spin(material, Vt):
    r = co.test6(material, Vt)
    assert r["sliding"]
    assert co.rel_err(r["beta"]) < 0.02, r


def test_7_opposite_spins_symmetric():
    spin = 5.0
    x, v, w = co.test7(spin)
    assert np.array_equal(x[0], -x[1])
    assert np.array_equal(v[0], -v[1])
    assert v[0, 1] == 0.0 and v[0, 2] == 0.0  # no tangential velocity
    assert w[0, 2] == spin and w[1, 2] == -spin and not w[:, :2].any()  # spins unchanged
    assert v[0, 0] < 0  # it did bounce


@pytest.mark.parametrize("Vt", [1.0, 2.0, 4.0])
def test_8_small_sphere_on_large_fixed_sphere(Vt):
    r = co.test8(Vt)
    assert r["sliding"]
    assert co.rel_err(r["beta"]) < 0.02, r
    assert co.rel_err(r["restitution"]) < 0.01, r
