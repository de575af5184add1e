"""The pile scene's graded zone: what it counts, the shell it gives, what it refuses, and the
--grade argument."""

import argparse
import math

import pytest

from femdem.errors import InputError
from femdem.io.arguments import grade_spec
from femdem.problems.pile_scene import PAPER, SMOKE, SMOKE_GRADED, PileScene


def test_a_graded_paper_scene_counts_the_grains_of_its_parts():
    """1 -> 2 with the fine core within 1.5 D: the count is the fine core's (a quarter of the
    zone's plan) plus the coarse rest's at an eighth, plus the transition, against the
    uniform zone's."""
    uniform = PileScene(**PAPER)
    graded = PileScene(**PAPER, grade_ratio=2.0)
    graded.check()
    R = uniform.dem_radius
    g = graded.grade()
    assert g.r_fine == 1.5e-3 and g.ramp == pytest.approx(2 * 2 * uniform.d50)
    # the plan's integral of g^-3, by hand: core, transition (g linear in rho), coarse
    a, b = g.r_fine / 1e-3, (g.r_fine + g.ramp) / 1e-3

    def ramp_part(n=20000):
        h = (b - a) / n
        return sum(
            2 * (a + (k + 0.5) * h) * h / (1 + (k + 0.5) / n) ** 3 for k in range(n)
        )  # 2 rho drho g^-3

    area = a * a + ramp_part() + (R * R - b * b) / 8.0
    want = uniform.estimate()["grains"] * area / (R * R)
    assert graded.estimate()["grains"] == pytest.approx(want, rel=1e-4)
    assert uniform.estimate()["grains"] / graded.estimate()["grains"] > 2.5


def test_the_shell_of_a_graded_zone_is_of_its_coarse_grains():
    u, g = PileScene(**PAPER), PileScene(**PAPER, grade_ratio=2.0)
    assert g.lengths()[2] == pytest.approx(2.0 * u.lengths()[2])
    assert u.grade() is None and u.grade_summary() == {}
    assert g.grade_summary() == {
        "S_min": 1.0,
        "S_max": 2.0,
        "r_fine_D": 1.5,
        "ramp_d50_coarse": 2.0,
    }


@pytest.mark.parametrize(
    "over,word",
    [
        (dict(grade_fine=0.6), "grade_fine"),  # the pile and two grains do not fit
        (dict(grade_fine=2.6), "transition"),  # it would end in the shell
        (dict(grade_ratio=9.0), "grade_ratio"),
        (dict(grade_ramp=-1.0), "grade_ramp"),
    ],
)
def test_a_grade_that_does_not_fit_is_refused_by_name(over, word):
    with pytest.raises(InputError, match=word):
        PileScene(**{**PAPER, "grade_ratio": 2.0, **over}).check()


def test_the_smoke_grade_fits():
    PileScene(**{**SMOKE, **SMOKE_GRADED, "scale": 2.0, "grade_ratio": 2.0}).check()


def test_the_grade_argument_reads_and_refuses():
    read = grade_spec()
    assert read("1:2") == (1.0, 2.0, None) and read("2:4:1.5") == (2.0, 4.0, 1.5)
    for bad in ("2:1", "1:9", "0:2", "nan:2", "1:2:0", "1", "1:2:3:4", "a:b", "1:inf"):
        with pytest.raises(argparse.ArgumentTypeError):
            read(bad)
    assert math.isclose(read("1.5:3")[1] / read("1.5:3")[0], 2.0)
