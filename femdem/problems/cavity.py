"""Closed-form estimates a pile test is checked against: the Mohr-Coulomb envelope of a set of
triaxial peaks, and the tip resistance of a deep pile from spherical cavity expansion in a
Mohr-Coulomb solid (Vesic 1977, "Design of pile foundations", NCHRP Synthesis 42). SI units,
compression positive, angles in radians."""

import math

import numpy as np

from ..errors import InputError


def mohr_coulomb_fit(sigma3, sigma1):
    """Cohesion c (Pa) and friction angle phi (rad) of the straight envelope through peak
    states (sigma3, sigma1) (Pa, at least two confinements): the least-squares line
    sigma1 = N sigma3 + 2 c sqrt(N) with N = (1 + sin phi) / (1 - sin phi). A slope N < 1
    (strength falling with confinement) gives phi < 0, returned as it is."""
    s3, s1 = np.asarray(sigma3, float), np.asarray(sigma1, float)
    if s3.size < 2 or s3.size != s1.size or np.ptp(s3) == 0:
        raise InputError(
            "mohr_coulomb_fit: give peak states at two or more different confinements 'sigma3'."
        )
    N, b = np.polyfit(s3, s1, 1)
    if N <= 0:
        raise InputError(
            f"mohr_coulomb_fit: the peak envelope has slope {N:.3g} <= 0; the peaks are not a "
            "Mohr-Coulomb solid (check the tests)."
        )
    phi = math.asin((N - 1.0) / (N + 1.0))
    return float(b / (2.0 * math.sqrt(N))), float(phi)


def vesic_factors(phi, rigidity):
    """Vesic's bearing factors (N_c*, N_sigma*) of a deep pile tip for friction angle ``phi``
    (rad) and reduced rigidity index I_rr (dimensionless)."""
    if rigidity <= 1.0:
        raise InputError(
            f"vesic_factors: the rigidity index must exceed 1, got {rigidity:.3g} (G / shear "
            "strength)."
        )
    if abs(phi) < 1e-9:  # the limit phi -> 0 (undrained): N_sigma* -> 1
        return 4.0 / 3.0 * (math.log(rigidity) + 1.0) + 0.5 * math.pi + 1.0, 1.0
    s = math.sin(phi)
    n_sigma = (
        3.0
        / (3.0 - s)
        * math.exp((0.5 * math.pi - phi) * math.tan(phi))
        * math.tan(0.25 * math.pi + 0.5 * phi) ** 2
        * rigidity ** (4.0 * s / (3.0 * (1.0 + s)))
    )
    return (n_sigma - 1.0) / math.tan(phi), n_sigma


def cavity_tip_resistance(c, phi, G, sigma_m, volumetric_strain=0.0):
    """Tip resistance q_b (Pa) of a deep pile by spherical cavity expansion (Vesic 1977):
    q_b = c N_c* + sigma_m N_sigma*, with the rigidity index I_r = G / (c + sigma_m tan phi)
    reduced to I_rr = I_r / (1 + I_r volumetric_strain) for the plastic zone's compaction.
    ``c`` (Pa), ``phi`` (rad), shear modulus ``G`` (Pa), in-situ mean stress ``sigma_m`` (Pa).
    Returns (q_b, I_rr)."""
    strength = c + sigma_m * math.tan(phi)
    if strength <= 0 or G <= 0:
        raise InputError(
            f"cavity_tip_resistance: needs G > 0 and c + sigma_m tan(phi) > 0, got G = {G:.3g} Pa, "
            f"c = {c:.3g} Pa, phi = {math.degrees(phi):.1f} deg."
        )
    rigidity = G / strength
    rigidity /= 1.0 + rigidity * volumetric_strain
    n_c, n_sigma = vesic_factors(phi, rigidity)
    return c * n_c + sigma_m * n_sigma, rigidity


def pooled_tip_resistance(strengths, G, sigma_m):
    """The cavity-expansion tip resistance from several samples' triaxial peaks pooled into
    one Mohr-Coulomb fit (three peaks of one sample give friction angles that scatter by
    several degrees between samples) and the samples' mean shear modulus. ``strengths``: dicts
    with "confinements_Pa" and "q_peak_Pa" (deviator at peak, Pa; ``Calibration.strength``);
    ``G``: each sample's shear modulus (Pa); ``sigma_m``: in-situ mean stress (Pa). Returns a
    dict: the peaks used, c (Pa), phi (degrees), G (Pa), q_b (Pa) and the rigidity index."""
    s3 = [a for st in strengths for a in st["confinements_Pa"]]
    s1 = [a + q for st in strengths for a, q in zip(st["confinements_Pa"], st["q_peak_Pa"])]
    c, phi = mohr_coulomb_fit(s3, s1)
    g = float(np.mean(G))
    q_b, rigidity = cavity_tip_resistance(c, phi, g, sigma_m)
    return {
        "peaks": len(s3),
        "c_Pa": c,
        "phi_deg": math.degrees(phi),
        "G_Pa": g,
        "q_b_cavity_Pa": q_b,
        "rigidity_index": rigidity,
    }
