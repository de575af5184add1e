"""The closed-form pile checks: the Mohr-Coulomb fit recovers a known envelope, and Vesic's
tip resistance reduces, at phi = 0, to Hill's spherical cavity limit pressure (integrated
here from equilibrium) plus the cone's (pi/2 + 1) c."""

import math

import numpy as np
import pytest

from femdem.errors import InputError
from femdem.problems.cavity import (
    cavity_tip_resistance,
    mohr_coulomb_fit,
    pooled_tip_resistance,
    vesic_factors,
)


def test_mohr_coulomb_fit_recovers_the_envelope():
    c, phi = 1.3e6, math.radians(27.0)
    N = (1 + math.sin(phi)) / (1 - math.sin(phi))
    s3 = np.array([0.1e6, 0.5e6, 2e6])
    s1 = N * s3 + 2 * c * math.sqrt(N)
    c_fit, phi_fit = mohr_coulomb_fit(s3, s1)
    assert c_fit == pytest.approx(c, rel=1e-12) and phi_fit == pytest.approx(phi, rel=1e-12)
    with pytest.raises(InputError, match="sigma3"):
        mohr_coulomb_fit([1e5], [1e6])


def _hill_sphere(c, G, sigma0, n=20000):
    """Tresca, incompressible: sigma_r - sigma_theta = 2 c in the plastic zone a < r < b,
    elastic beyond, (b / a)^3 = G / c; integrate d sigma_r / dr = -4 c / r from b to a."""
    a, b = 1.0, (G / c) ** (1.0 / 3.0)
    r = np.geomspace(b, a, n)
    s = sigma0 + 4.0 * c / 3.0  # at the elastic-plastic boundary
    for r0, r1 in zip(r[:-1], r[1:]):
        s += -4.0 * c / (0.5 * (r0 + r1)) * (r1 - r0)
    return s


def test_phi_zero_is_hills_cavity_plus_the_cone():
    c, G, s0 = 2e6, 3e8, 1e5
    q_b, I_rr = cavity_tip_resistance(c, 0.0, G, s0)
    assert I_rr == pytest.approx(G / c)
    assert q_b - (0.5 * math.pi + 1.0) * c == pytest.approx(_hill_sphere(c, G, s0), rel=1e-6)


def test_small_friction_tends_to_the_frictionless_factors():
    for I in (10.0, 150.0):
        nc0, ns0 = vesic_factors(0.0, I)
        nc, ns = vesic_factors(1e-7, I)
        assert nc == pytest.approx(nc0, rel=1e-5) and ns == pytest.approx(ns0, rel=1e-5)


def test_resistance_grows_with_friction_and_rigidity_and_falls_with_compaction():
    base, _ = cavity_tip_resistance(1e6, math.radians(25.0), 1e8, 1e5)
    assert cavity_tip_resistance(1e6, math.radians(35.0), 1e8, 1e5)[0] > base
    assert cavity_tip_resistance(1e6, math.radians(25.0), 4e8, 1e5)[0] > base
    assert (
        cavity_tip_resistance(1e6, math.radians(25.0), 1e8, 1e5, volumetric_strain=0.05)[0] < base
    )
    with pytest.raises(InputError, match="G > 0"):
        cavity_tip_resistance(-1e5, 0.0, 1e8, 1e5)


def test_pooled_peaks_give_one_fit_of_all_samples():
    # three samples of one envelope, each with its own peak noise: the pooled fit is the fit
    # of the nine peaks together, and its estimate the closed form at the samples' mean G
    c, phi = 2.4e6, math.radians(8.0)
    N = (1 + math.sin(phi)) / (1 - math.sin(phi))
    s3 = [0.1e6, 0.5e6, 2e6]
    noise = [[0.2e6, -0.3e6, 0.1e6], [-0.1e6, 0.25e6, -0.2e6], [0.05e6, 0.0, 0.3e6]]
    strengths = [
        {
            "confinements_Pa": s3,
            "q_peak_Pa": [N * a + 2 * c * math.sqrt(N) - a + e for a, e in zip(s3, n)],
        }
        for n in noise
    ]
    G = [1.5e8, 1.4e8, 1.7e8]
    got = pooled_tip_resistance(strengths, G, 1e5)
    all_s3 = s3 * 3
    all_s1 = [a + q for st in strengths for a, q in zip(st["confinements_Pa"], st["q_peak_Pa"])]
    c_fit, phi_fit = mohr_coulomb_fit(all_s3, all_s1)
    assert got["peaks"] == 9 and got["c_Pa"] == c_fit and got["phi_deg"] == math.degrees(phi_fit)
    assert abs(got["phi_deg"] - 8.0) < 2.0  # (the noise moves the pooled angle little)
    q_b, rigidity = cavity_tip_resistance(c_fit, phi_fit, np.mean(G), 1e5)
    assert got["q_b_cavity_Pa"] == q_b and got["rigidity_index"] == rigidity
    # each sample alone scatters more than the pool moves
    alone = [
        math.degrees(mohr_coulomb_fit(s3, [a + q for a, q in zip(s3, st["q_peak_Pa"])])[1])
        for st in strengths
    ]
    assert max(alone) - min(alone) > abs(got["phi_deg"] - 8.0)
