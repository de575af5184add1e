"""Sample generation (femdem/dem/sample.py): sizes from the PSD, porosity reached and
measured, an unreachable porosity refused with what was reached, bonds by gap, save/load."""

import numpy as np
import pytest

from femdem.dem.sample import MAASTRICHT_PSD, Sample, draw_diameters, measured_porosity, radius_expansion
from femdem.errors import InputError

BOX = [0.6e-3] * 3  # m: some 180 Maastricht grains at n = 0.52


@pytest.fixture(scope="module")
def sample():
    return radius_expansion([0, 0, 0], BOX, 0.52, seed=2)


def test_diameters_follow_the_psd_by_mass():
    d = draw_diameters(200_000, rng=np.random.default_rng(0))
    o = np.argsort(d)
    passing = 100 * np.cumsum(d[o] ** 3) / np.sum(d**3)
    pct, dia = MAASTRICHT_PSD
    for p in (10, 30, 50, 70, 90):
        assert np.interp(p, passing, d[o]) == pytest.approx(np.interp(p, pct, dia), rel=0.02)
    assert d.min() >= dia[0] and d.max() <= dia[-1]
    assert draw_diameters(10, scale=4.0, rng=np.random.default_rng(1)).min() >= 4 * dia[0]


def test_measured_porosity_against_monte_carlo():
    """Two overlapping spheres, one poking out of the box: the lens and cap formulas against
    a million random points."""
    x = np.array([[0.3, 0.5, 0.5], [0.6, 0.5, 0.5]])
    r = np.array([0.25, 0.2])
    lo, hi = np.zeros(3), np.array([1.0, 1.0, 0.6])
    x[1, 2] = 0.5  # reaches z = 0.7 > 0.6: a cap is cut off
    pts = np.random.default_rng(0).uniform(lo, hi, (1_000_000, 3))
    inside = (np.linalg.norm(pts[:, None, :] - x[None], axis=2) < r).any(axis=1)
    assert measured_porosity(x, r, lo, hi) == pytest.approx(1 - inside.mean(), abs=2e-3)


def test_radius_expansion_reaches_the_target(sample):
    assert abs(sample.porosity - 0.52) <= 0.005
    assert sample.porosity == pytest.approx(measured_porosity(sample.x, sample.r, sample.lo, sample.hi))
    assert np.all(sample.x - sample.r[:, None] >= -0.05 * sample.r[:, None])  # inside the walls
    assert np.all(sample.x + sample.r[:, None] <= np.array(BOX) + 0.05 * sample.r[:, None])


def test_unreachable_porosity_says_what_was_reached():
    with pytest.raises(InputError, match=r"cannot be reached.*settled at 0\.\d+"):
        radius_expansion([0, 0, 0], BOX, 0.30, seed=2, stages=3, steps_per_stage=100, settle_steps=200)


def test_bonds_by_gap_against_brute_force(sample):
    g_b = 0.4 * MAASTRICHT_PSD[1][0]
    count = sample.install_bonds(g_b)
    x, r = sample.x, sample.r
    gap = np.linalg.norm(x[:, None] - x[None], axis=2) - r[:, None] - r[None]
    i, j = np.nonzero(np.triu(gap <= g_b, 1))
    assert count == i.size > 0
    assert {tuple(sorted(b)) for b in sample.bonds.tolist()} == set(zip(i.tolist(), j.tolist()))


def test_save_and_load_round_trip(sample, tmp_path):
    sample.install_bonds(1e-5)
    sample.save(tmp_path / "s.npz")
    back = Sample.load(tmp_path / "s.npz")
    assert np.array_equal(back.x, sample.x) and np.array_equal(back.r, sample.r)
    assert np.array_equal(back.bonds, sample.bonds) and back.porosity == sample.porosity
    assert back.meta["target_porosity"] == 0.52 and back.meta["g_b"] == 1e-5


def test_bad_input_is_named():
    with pytest.raises(InputError, match="psd"):
        draw_diameters(5, psd=([0, 50], [1e-4, 2e-4]))
    with pytest.raises(InputError, match="porosity"):
        radius_expansion([0, 0, 0], BOX, 1.2)
    with pytest.raises(InputError, match="smaller than the largest grain"):
        radius_expansion([0, 0, 0], [1e-4] * 3, 0.5)
