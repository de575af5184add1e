"""Overlap geometry: depth functions, shell membership, weights."""

import numpy as np
import pytest

from femdem.coupling import Overlap, box_core, cylinder_core, halfspace_core
from femdem.errors import InputError


def test_box_core_depth_shell_and_weights():
    ov = Overlap(box_core([0, 0, 0], [1, 1, 1]), thickness=0.2, w_min=0.1)
    x = np.array(
        [[0.5, 0.5, 0.5], [1.1, 0.5, 0.5], [0.5, -0.15, 0.5], [1.3, 0.5, 0.5], [1.1, 1.1, 0.5]]
    )
    assert np.allclose(ov.depth(x), [-0.5, 0.1, 0.15, 0.3, 0.1])
    assert ov.in_shell(x).tolist() == [False, True, True, False, True]
    assert ov.in_core(x).tolist() == [True, False, False, False, False]
    assert np.allclose(ov.ramp(x), [0.0, 0.1 + 0.9 * 0.5, 0.1 + 0.9 * 0.75, 1.0, 0.1 + 0.9 * 0.5])
    assert ov.step(x).tolist() == [0.0, 1.0, 1.0, 1.0, 1.0]


def test_cylinder_and_halfspace_cores():
    cyl = cylinder_core(0.5, z_bottom=-2.0)
    x = np.array([[0.0, 0.0, 0.0], [0.6, 0.0, -1.0], [0.0, 0.0, -2.3]])
    assert np.allclose(cyl(x), [-0.5, 0.1, 0.3])
    half = halfspace_core([1.0, 0, 0], [1.0, 0, 0])
    assert np.allclose(half(np.array([[0.5, 3, 3], [1.5, 0, 0]])), [0.5, -0.5])


def test_bad_geometry_is_named():
    with pytest.raises(InputError, match="thickness"):
        Overlap(box_core([0, 0, 0], [1, 1, 1]), thickness=0.0)
    with pytest.raises(InputError, match="w_min"):
        Overlap(box_core([0, 0, 0], [1, 1, 1]), thickness=0.1, w_min=1.0)
    with pytest.raises(InputError, match="hi > lo"):
        box_core([0, 0, 0], [1, -1, 1])
