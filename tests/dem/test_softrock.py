"""The soft-rock parameter object: the paper's calibration by default and the upscaling rule."""

import pytest

from femdem.dem.softrock import SoftRock
from femdem.errors import InputError


def test_defaults_are_the_maastricht_calibration():
    r = SoftRock()
    assert (r.E_bond, r.E_mod, r.sigma_c, r.sigma_t, r.cohesion) == (
        2.5e9,
        0.63e9,
        22e6,
        4e6,
        4.5e6,
    )
    assert r.d00 == pytest.approx(65.5e-6)
    assert r.u_c == pytest.approx(0.061 * 65.5e-6) and r.g_a == pytest.approx(0.13 * 65.5e-6)


def test_upscaling_scales_lengths_only():
    r, s = SoftRock(), SoftRock().upscaled(4.0)
    for name in ("d00", "u_c", "g_a", "g_b"):
        assert getattr(s, name) == pytest.approx(4.0 * getattr(r, name)), name
    assert s.sizes()[1] == pytest.approx(4.0 * r.sizes()[1])
    for name in (
        "E_bond",
        "kappa_bond",
        "E_mod",
        "kappa",
        "sigma_t",
        "sigma_c",
        "cohesion",
        "theta_c",
        "mu",
    ):
        assert getattr(s, name) == getattr(r, name), name
    assert s.upscaled(0.5).d00 == pytest.approx(2.0 * r.d00)


def test_bad_values_are_named():
    with pytest.raises(InputError, match="sigma_t"):
        SoftRock(sigma_t=-1.0)
    with pytest.raises(InputError, match="'S'"):
        SoftRock().upscaled(0.0)
