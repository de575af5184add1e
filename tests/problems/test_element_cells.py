"""The element-test cells (femdem/problems/element_tests.py): the paper's cylinder with the
authors' grain-wall contacts, the prism, and the case's bad input refused by name."""

import os
import re
import subprocess
import sys

import numpy as np
import pytest

from femdem.dem.softrock import SoftRock
from femdem.errors import InputError
from femdem.problems.element_tests import (
    CylinderCell,
    TriaxialCell,
    check_cylinder,
    rock_sample,
    wall_contact,
)

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
ROCK = SoftRock()


@pytest.fixture(scope="module")
def cylinder(tmp_path_factory):
    return rock_sample(
        ROCK, [0.6e-3, 0.6e-3, 1.2e-3], 0.52, 0, str(tmp_path_factory.mktemp("s")), shape="cylinder"
    )


def test_authors_walls_stand_back_by_their_gap(cylinder):
    """The walls are placed their activation gap outside the sample: the bonded sample
    starts unloaded (an authors' wall at the faces would push with E_mod 1e10 over 0.2 d00)."""
    cell = CylinderCell(cylinder, ROCK)
    material, gap = wall_contact(ROCK, "authors")
    assert gap == pytest.approx(0.2 * ROCK.d00) and material["E_mod"] == 1e10
    (cx, cy), R = cylinder.cylinder
    assert cell.side.radius == pytest.approx(R + gap)
    np.testing.assert_allclose(cell.lengths(), [2 * R, 2 * R, 1.2e-3], rtol=1e-12)
    cell.sim.run(20)
    assert max(abs(w.normal_force) for w in cell.walls) < 1e-3 * ROCK.sigma_t * ROCK.d00**2
    assert cell.broken() == 0


def test_cylinder_consolidates_to_its_pressure_and_servo_areas_match(cylinder):
    cell = CylinderCell(cylinder, ROCK)
    cell.consolidate(1e6)
    s = cell.stresses()
    assert np.all(np.abs(s / 1e6 - 1) < 0.01) and s[0] == s[1]
    # the servos' areas (compiled Lengths with the gap offsets) are the cell's areas
    cell.servo(range(3), 1e6, 1.0)
    areas = [sv.area() for sv in cell.sim.servos]
    A = cell.areas()
    assert areas == pytest.approx([A[2], A[2], A[0]], rel=1e-12)
    # the stresses are the wall normal forces over these areas
    D, _, H = cell.lengths()
    assert s[0] == pytest.approx(cell.side.normal_force / (np.pi * D * H), rel=1e-12)
    # servo walls change speed every step: their work is booked with the force at both ends
    # of each move (booked with one end's, this consolidation's ledger was 1.5e-3 out)
    assert abs(cell.sim.energy_balance()["relative_error"]) < 1e-4


def test_prism_keeps_its_plain_walls_and_the_authors_option(cylinder, tmp_path):
    box = rock_sample(ROCK, [0.6e-3, 0.6e-3, 1.2e-3], 0.52, 0, str(tmp_path))
    plain = TriaxialCell(box, ROCK)
    assert plain.gap == 0.0 and plain.walls[0].material == {"mu": 0.0}
    authors = TriaxialCell(box, ROCK, walls="authors")
    np.testing.assert_allclose(authors.lengths(), plain.lengths(), rtol=1e-12)
    assert authors.walls[0].point[0] == pytest.approx(plain.walls[0].point[0] - 0.2 * ROCK.d00)
    with pytest.raises(InputError, match="'walls'"):
        TriaxialCell(box, ROCK, walls="rough")
    with pytest.raises(InputError, match="must be a cylinder"):
        CylinderCell(box, ROCK)


def test_a_cylinder_under_five_grains_across_is_refused():
    check_cylinder(ROCK, 0.6e-3)
    with pytest.raises(InputError, match=r"median grains.*at least 0\.58"):
        check_cylinder(ROCK, 0.4e-3)


@pytest.mark.parametrize(
    "args,words",
    [
        (["--confinements", "2.5,1"], r"increasing numbers in \(0, 100\] MPa"),
        (["--confinements", "0,1"], r"increasing numbers in \(0, 100\] MPa"),
        (["--confinements", "a,b"], "numbers in MPa"),
        (
            ["--rate", "2000", "--confinements", "0.2"],
            r"inertial number .* > 0.01.*lower --rate to at most",
        ),
        (["--min-rate", "60"], "--min-rate must lie"),
        (["--size", "0.4"], r"--size: a cylinder 0.4 mm across"),
        (["--rate-study", "--min-rate", "300", "--rate", "200"], "--min-rate must lie"),
    ],
)
def test_case_bad_input_is_named_before_work(args, words, tmp_path):
    res = subprocess.run(
        [
            sys.executable,
            os.path.join(ROOT, "cases", "triaxial.py"),
            "--out",
            str(tmp_path / "o"),
            "--samples",
            str(tmp_path / "s"),
            *args,
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode != 0
    assert re.search(words, res.stderr), res.stderr[-1500:]
    assert not (tmp_path / "s").exists()  # refused before a sample was made


def test_rock_options_reach_the_rock_and_the_law():
    import argparse

    from femdem.problems.element_tests import add_rock_options, rock_from

    parser = argparse.ArgumentParser()
    add_rock_options(parser)
    rock, law = rock_from(
        parser.parse_args(
            ["--g-b", "0.13", "--no-spin-lock", "--update", "authors", "--scale", "2"]
        )
    )
    assert (
        rock.g_b_over_d00 == 0.13
        and rock.g_b == pytest.approx(0.13 * 2 * ROCK.d00)
        and rock.scale == 2.0
    )
    assert law == {"handover": "damage", "update": "authors", "lock_spins": False}
    rock, law = rock_from(parser.parse_args([]))
    assert rock == ROCK and law["lock_spins"] and law["update"] == "closest-point"
    # argparse refuses it by name (the property test reads the message)
    with pytest.raises(SystemExit):
        parser.parse_args(["--g-b", "-1"])
    args = parser.parse_args([])
    args.g_b = -1.0  # as a script that fills the options itself would
    with pytest.raises(InputError, match="--g-b"):
        rock_from(args)


def test_roughness_scores_jumps_not_smooth_curves():
    from femdem.problems.element_tests import roughness

    eps = np.linspace(0, 0.1, 5001)
    smooth = 5e6 * eps / (0.02 + eps)
    assert roughness(eps, smooth) < 3e-3  # its curvature at the start: 1.1e-3
    # +-5 % each 1e-3 of strain
    jagged = smooth + 0.05 * smooth.max() * np.sign(np.sin(2 * np.pi * eps / 2e-3))
    assert 0.05 < roughness(eps, jagged) < 0.25


@pytest.mark.parametrize(
    "option,value",
    [
        ("far_field", "yes"),
        ("local_damping", 1.5),
        ("local_damping", float("nan")),
        ("safety", 0.0),
        ("safety", 2.0),
    ],
)
def test_a_cell_checks_its_options_when_it_is_made(option, value, tmp_path_factory):
    box = rock_sample(
        ROCK, [0.6e-3, 0.6e-3, 1.2e-3], 0.52, 0, str(tmp_path_factory.getbasetemp() / "cells_box")
    )
    with pytest.raises(InputError, match=f"TriaxialCell: '{option}'"):
        TriaxialCell(box, ROCK, **{option: value})
