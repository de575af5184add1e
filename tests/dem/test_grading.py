"""Graded samples (femdem.dem.grading): the grades' factors, a graded fill's grain sizes and
number densities against the grade, bonds installed at the pair's own g_b, and the engine's
refusal of length scales a law does not read."""

import numpy as np
import pytest

from femdem.dem import BondDamageLaw, LinearLaw, Particles, Simulation
from femdem.dem.grading import PlanarGrade, RadialGrade, pair_scale
from femdem.dem.sample import Sample, radius_expansion
from femdem.dem.softrock import SoftRock
from femdem.errors import InputError


def test_the_grades_ramp_from_one_to_their_ratio():
    x = np.zeros((5, 3))
    x[:, 0] = [0.0, 1.0, 1.5, 2.0, 5.0]
    g = RadialGrade(3.0, r_fine=1.0, ramp=1.0).factor(x)
    assert g.tolist() == [1.0, 1.0, 2.0, 3.0, 3.0]
    step = PlanarGrade(2.0, start=1.0, ramp=0.0).factor(x)
    assert step.tolist() == [1.0, 1.0, 2.0, 2.0, 2.0]
    off_axis = RadialGrade(2.0, r_fine=1.0, ramp=0.0, centre=(5.0, 0.0)).factor(x)
    assert off_axis.tolist() == [2.0, 2.0, 2.0, 2.0, 1.0]
    assert pair_scale(np.array([1.0, 2.0]), np.array([0]), np.array([1])).tolist() == [1.5]


@pytest.mark.parametrize(
    "make,word",
    [
        (lambda: RadialGrade(0.5, 1.0, 0.0), "ratio"),
        (lambda: RadialGrade(20.0, 1.0, 0.0), "ratio"),
        (lambda: RadialGrade(2.0, -1.0, 0.0), "r_fine"),
        (lambda: RadialGrade(2.0, 1.0, float("nan")), "ramp"),
        (lambda: PlanarGrade(2.0, 0.0, 0.0, axis=3), "axis"),
        (lambda: PlanarGrade(2.0, float("inf"), 0.0), "start"),
    ],
)
def test_a_bad_grade_is_refused_by_name(make, word):
    with pytest.raises(InputError, match=word):
        make()


def test_a_graded_fill_has_the_grade_in_its_sizes_and_counts():
    """A box graded 1 -> 2 across its middle (a step at x = L/2): the coarse grains are twice
    the size, both halves hold the same solid volume, the whole is at the target porosity,
    and the grains stay near where their size was drawn (fine ones sift some way into the
    coarse half's pores: a coarse grain's pores are of a fine grain's size)."""
    rock = SoftRock()
    L = np.array([3.0e-3, 1.5e-3, 1.5e-3])
    grade = PlanarGrade(2.0, start=0.5 * L[0], ramp=0.0)
    s = radius_expansion(np.zeros(3), L, 0.52, psd=rock.psd, scale=2.0, seed=1, grade=grade)
    assert abs(s.porosity - 0.52) <= 0.005
    assert set(np.unique(s.length_scale)) == {1.0, 2.0}
    fine = s.x[:, 0] < 0.5 * L[0]
    assert np.mean(s.length_scale[fine] == 1.0) > 0.95  # no coarse grain wanders far in
    # measured 0.07-0.09 over three seeds; undamped growth (0.05) carries the fines farther
    assert np.mean(np.abs(s.length_scale - grade.factor(s.x))) < 0.15
    d_fine = 2 * np.median(s.r[s.length_scale == 1.0])
    d_coarse = 2 * np.median(s.r[s.length_scale == 2.0])
    assert 1.8 < d_coarse / d_fine < 2.2
    solid = [float(np.sum(s.r[m] ** 3)) for m in (fine, ~fine)]
    assert abs(solid[0] / solid[1] - 1.0) < 0.15  # 0.98-1.12 over three seeds
    assert s.meta["grade"] == grade.describe()


def test_bonds_of_a_graded_pair_reach_its_own_g_b():
    """Two grains g_b_pair apart: bonded when their mean scale makes g_b that long, not
    when they are uniform."""
    g_b, R = 1e-5, 5e-5
    x = np.array([[0.0, 0.0, 0.0], [2 * R + 1.4 * g_b, 0.0, 0.0]])
    r = np.array([R, R])
    uniform = Sample(x, r, -np.ones(3), np.ones(3), 0.5)
    graded = Sample(x, r, -np.ones(3), np.ones(3), 0.5, length_scale=[1.0, 2.0])
    assert uniform.install_bonds(g_b) == 0
    assert graded.install_bonds(g_b) == 1  # 1.4 g_b <= 1.5 g_b
    assert graded.particles(2600.0).length_scale.tolist() == [1.0, 2.0]


def test_a_law_that_does_not_read_length_scales_refuses_them():
    p = Particles(np.zeros((1, 3)), 1e-3, length_scales=2.0)
    with pytest.raises(InputError, match="length scales"):
        Simulation(p, LinearLaw(E_mod=1e8))
    with pytest.raises(InputError, match="length_scales"):
        Particles(np.zeros((1, 3)), 1e-3, length_scales=0.0)


def test_the_list_reach_grows_with_the_largest_scale():
    law = BondDamageLaw(SoftRock())
    x = np.array([[0.0, 0.0, 0.0], [1e-3, 0.0, 0.0]])
    plain = Simulation(Particles(x, 5e-5), law, dt=1e-9)
    graded = Simulation(Particles(x, 5e-5, length_scales=[1.0, 2.5]), law, dt=1e-9)
    assert plain.reach == law.interaction_range
    assert graded.reach == pytest.approx(2.5 * law.interaction_range, rel=1e-15)


@pytest.mark.parametrize("parallel", [True, False], ids=["threaded", "serial"])
def test_an_ungraded_scene_skips_the_scales_for_the_same_numbers(parallel):
    """With every scale 1 the kernels get an empty scale array (the soft-rock kernel then sets
    a bond's material once a chunk); on a block whose bonds yield and break, that gives the
    bits of the kernel handed the scales, pair by pair."""
    import copy

    from scenes import bonded_scene

    from femdem.dem.softrock.bond import S_D
    from femdem.dem.softrock.law import H_S

    sim = bonded_scene(parallel=parallel)
    assert sim.pair_scales().size == 0
    damaged = 0
    for _ in range(12):
        sim.run(50)
        plain, full = copy.deepcopy(sim), copy.deepcopy(sim)
        full.pair_scales = lambda s=full: s.p.length_scale
        for u, v in zip(plain.pair_forces(sim.dt), full.pair_forces(sim.dt)):
            assert np.array_equal(u, v)
        assert np.array_equal(plain.hist, full.hist)
        damaged = max(damaged, int(np.sum(sim.hist[:, H_S + S_D] > 0.0)))
    assert damaged > 0 and sim.intact_bonds() < sim.bonds_installed, "bonds must yield and break"
    x = np.array([[0.0, 0.0, 0.0], [1e-3, 0.0, 0.0]])
    graded = Simulation(
        Particles(x, 5e-5, length_scales=[1.0, 2.0]), BondDamageLaw(SoftRock()), dt=1e-9
    )
    assert graded.pair_scales() is graded.p.length_scale


def test_a_graded_pair_is_listed_within_its_own_reach_for_the_same_motion():
    """Each pair of a graded scene is listed (and visited by the pair kernel) within its law's
    reach times its own scale, not the largest pair's: a bonded block whose scales grow from 1
    to 4 across it lists fewer pairs, and a platen crushing it for 2000 steps (bonds break,
    the list is rebuilt) moves every grain to the same bits as with the largest reach for
    every pair (the pairs left out carry no force: beyond their reach the law gives none)."""
    from scenes import bonded_scene

    def block():
        sim = bonded_scene()
        p = sim.p
        span = np.ptp(p.x[:, 0])
        scaled = Particles(
            p.x,
            p.r,
            density=SoftRock().density,
            length_scales=1.0 + 3.0 * (p.x[:, 0] - p.x[:, 0].min()) / span,
        )
        new = Simulation(scaled, BondDamageLaw(SoftRock()), sim.walls, safety=0.5, skin=sim.skin)
        new.install_bonds(
            np.argwhere(
                np.triu(np.linalg.norm(p.x[:, None] - p.x[None], axis=2) < 2.1 * p.r.max(), 1)
            )
        )
        return new

    own, largest = block(), block()
    largest.pair_reach = lambda s=largest: (s.reach + s.skin, None, s.reach)
    largest.kernel_reach = lambda s=largest: s.reach
    largest.rebuild_list()
    largest.refresh_stable_step()
    # one fixed step for both, well inside either list's bound (the shorter list's is larger)
    dt = 0.3 * min(own.dt_stable, largest.dt_stable)
    own.set_dt(dt)
    largest.set_dt(dt)
    assert own.pair_reach()[1] is not None and own.nbr.size < largest.nbr.size
    broke = own.intact_bonds()
    own.run(2000)
    largest.run(2000)
    assert own.rebuilds > 1 and own.intact_bonds() < broke, "the block must break and rebuild"
    assert np.array_equal(own.p.x, largest.p.x) and np.array_equal(own.p.v, largest.p.v)
    assert np.array_equal(own.p.w, largest.p.w)
    assert own.nbr.size < largest.nbr.size
    # the list holds exactly the pairs within their own reach plus the skin (where the
    # particles stood at its last build)
    x, r, ls = own.x_ref, own.p.r, own.p.length_scale
    i, j = np.triu_indices(len(r), 1)
    gap = np.linalg.norm(x[j] - x[i], axis=1) - r[i] - r[j]
    within = gap < own.law.interaction_range * 0.5 * (ls[i] + ls[j]) + own.skin
    rows = np.repeat(np.arange(len(r)), np.diff(own.row_start))
    listed = set(zip(rows.tolist(), own.nbr.tolist()))
    assert listed == set(zip(i[within].tolist(), j[within].tolist()))
