"""Sample generation (femdem/dem/sample.py): sizes from the PSD, porosity reached and
measured, an unreachable porosity refused with what was reached, bonds by gap, save/load."""

import numpy as np
import pytest

from femdem.dem.sample import (
    MAASTRICHT_PSD,
    Sample,
    coordination,
    draw_diameters,
    inside_faces,
    measured_porosity,
    radius_expansion,
)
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


def test_cylinder_porosity_against_monte_carlo():
    """A sphere poking out through a cylinder's side and one through its top: the plane-cap
    reading of the side against random points (grain : cylinder radius 1 : 8)."""
    lo, hi = np.zeros(3), np.array([2.0, 2.0, 1.5])  # cylinder: centre (1, 1), radius 1
    x = np.array([[1.0 + 0.95, 1.0, 0.6], [0.8, 1.1, 1.45], [1.0, 1.0, 0.7]])
    r = np.array([0.125, 0.125, 0.2])
    pts = np.random.default_rng(1).uniform(lo, hi, (2_000_000, 3))
    pts = pts[np.hypot(pts[:, 0] - 1.0, pts[:, 1] - 1.0) < 1.0]
    inside = (np.linalg.norm(pts[:, None, :] - x[None], axis=2) < r).any(axis=1)
    assert measured_porosity(x, r, lo, hi, "cylinder") == pytest.approx(1 - inside.mean(), abs=2e-4)


@pytest.fixture(scope="module")
def cylinder():
    return radius_expansion([0, 0, 0], [0.6e-3, 0.6e-3, 0.9e-3], 0.52, seed=3, shape="cylinder")


def test_cylinder_sample(cylinder):
    c, R = cylinder.cylinder
    assert cylinder.shape == "cylinder" and abs(cylinder.porosity - 0.52) <= 0.005
    rho = np.hypot(cylinder.x[:, 0] - c[0], cylinder.x[:, 1] - c[1])
    assert np.all(rho + cylinder.r <= R * (1 + 1e-12))  # within the cylindrical face (inside_faces)
    assert np.all(cylinder.x[:, 2] - cylinder.r >= -1e-18) and np.all(
        cylinder.x[:, 2] + cylinder.r <= 0.9e-3 + 1e-18
    )
    solid = np.sum(4 / 3 * np.pi * cylinder.r**3)
    # the solid of the cylinder
    assert solid / (np.pi * R * R * 0.9e-3) == pytest.approx(0.48, rel=0.01)


def test_floating_grains_removed_and_coordination_against_brute_force(cylinder):
    s = Sample(
        cylinder.x.copy(),
        cylinder.r.copy(),
        cylinder.lo,
        cylinder.hi,
        cylinder.porosity,
        cylinder.meta,
    )
    g_b, g_a = 0.4 * MAASTRICHT_PSD[1][0], 0.13 * MAASTRICHT_PSD[1][0]
    lone = s.x.mean(axis=0)
    s.x = np.vstack([s.x, lone + [0, 0, 2e-3]])  # a grain far from all others
    s.r = np.r_[s.r, 5e-5]
    s.length_scale = np.r_[s.length_scale, 1.0]
    s.install_bonds(g_b)
    unbonded = np.flatnonzero(np.bincount(s.bonds.ravel(), minlength=s.r.size) == 0)
    assert s.r.size - 1 in unbonded
    kept = np.delete(s.x, unbonded, axis=0)
    assert s.remove_floating() == unbonded.size == s.meta["floating_removed"]
    assert np.array_equal(s.x, kept) and s.bonds.max() < s.r.size
    renumbered = {tuple(sorted(b)) for b in s.bonds.tolist()}
    s.install_bonds(g_b)  # the renumbered bonds are the pairs found again on the kept grains
    assert {tuple(sorted(b)) for b in s.bonds.tolist()} == renumbered
    # coordination, with half the bonds dropped so far-field and touching pairs exist
    half = s.bonds[::2]
    got = coordination(s.x, s.r, half, g_a)
    gap = np.linalg.norm(s.x[:, None] - s.x[None], axis=2) - s.r[:, None] - s.r[None]
    np.fill_diagonal(gap, np.inf)
    B = np.zeros_like(gap, bool)
    B[half[:, 0], half[:, 1]] = B[half[:, 1], half[:, 0]] = True
    n = s.r.size
    assert got["bonds"] == pytest.approx(2 * len(half) / n)
    assert got["touching"] == pytest.approx(np.sum(~B & (gap <= 0)) / n)
    assert got["far_field"] == pytest.approx(np.sum(~B & (gap > 0) & (gap <= g_a)) / n)
    linked = B.any(axis=1) | (~B & (gap <= g_a)).any(axis=1)
    assert got["floating"] == pytest.approx(1 - linked.mean())


def test_radius_expansion_reaches_the_target(sample):
    assert abs(sample.porosity - 0.52) <= 0.005
    assert sample.porosity == pytest.approx(
        measured_porosity(sample.x, sample.r, sample.lo, sample.hi)
    )
    assert np.all(sample.x - sample.r[:, None] >= -1e-18)  # within the faces (inside_faces)
    assert np.all(sample.x + sample.r[:, None] <= np.array(BOX) + 1e-18)


def test_unreachable_porosity_says_what_was_reached():
    with pytest.raises(InputError, match=r"cannot be reached.*settled at 0\.\d+"):
        radius_expansion(
            [0, 0, 0], BOX, 0.30, seed=2, stages=3, steps_per_stage=100, settle_steps=200
        )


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
    with pytest.raises(InputError, match="'shape'"):
        radius_expansion([0, 0, 0], BOX, 0.5, shape="sphere")
    with pytest.raises(InputError, match="equal x and y sides"):
        radius_expansion([0, 0, 0], [1e-3, 2e-3, 2e-3], 0.5, shape="cylinder")


def test_inside_faces_moves_only_the_grains_that_stick_out():
    lo, hi = np.zeros(3), np.array([1.0, 1.0, 2.0])
    r = np.array([0.1, 0.1, 0.2, 0.1])
    x = np.array([[0.5, 0.5, 1.0], [0.95, 0.5, 1.0], [0.5, 0.5, 1.9], [0.05, 0.99, -0.3]])
    box = inside_faces(x, r, lo, hi)
    assert np.array_equal(box[0], x[0]) and np.allclose(box[1], [0.9, 0.5, 1.0])
    assert np.allclose(box[2], [0.5, 0.5, 1.8]) and np.allclose(box[3], [0.1, 0.9, 0.1])
    cyl = inside_faces(x, r, lo, hi, "cylinder")  # radius 0.5 about (0.5, 0.5)
    rho = np.hypot(cyl[:, 0] - 0.5, cyl[:, 1] - 0.5)
    assert np.array_equal(cyl[0], x[0]) and np.all(rho + r <= 0.5 + 1e-15)
    assert cyl[1, 0] == pytest.approx(0.9) and cyl[1, 1] == 0.5  # moved along its radius only
    assert cyl[3, 2] == pytest.approx(0.1) and np.allclose(
        np.arctan2(cyl[3, 1] - 0.5, cyl[3, 0] - 0.5), np.arctan2(0.49, -0.45)
    )
