"""The soft-rock model's parameters in one object, with the particle-upscaling rule.

Defaults: the Maastricht calcarenite calibration of Zheng, Previtali, Ciantia & Knappett
(docs/theory.md, section 2). Lengths tied to the grain size (u_c, g_a, g_b) are given as
fractions of d00, the smallest diameter of the PSD, as the paper gives them.

Upscaling by S (the authors' user guide): radii, u_c, g_a and g_b are multiplied by S; the
moduli, stiffness ratios, strengths and theta_c are unchanged.
"""

from dataclasses import dataclass, field, replace

import numpy as np

from ...errors import InputError, positive

# Tuffeau de Maastricht (docs/theory.md): percent passing and diameter (m)
MAASTRICHT_PSD = (
    np.arange(0.0, 101.0, 10.0),
    1e-6 * np.array([65.5, 77.8, 90.0, 99.5, 107.9, 116.5, 124.7, 135.0, 148.2, 164.8, 180.5]),
)


@dataclass(frozen=True)
class SoftRock:
    """Bond and contact parameters (SI units). ``psd``: (percent passing, diameters m)."""

    E_bond: float = 2.5e9  # Pa, bonded effective modulus Ē_mod
    kappa_bond: float = 2.4  # k̄n / k̄s
    E_mod: float = 0.63e9  # Pa, unbonded effective modulus
    kappa: float = 2.4  # kn / ks
    mu: float = 0.5  # unbonded friction
    sigma_t: float = 4.0e6  # Pa
    sigma_c: float = 22.0e6  # Pa
    cohesion: float = 4.5e6  # Pa
    u_c_over_d00: float = 0.061  # softening length / d00 (normal and shear)
    theta_c: float = 0.04  # rad
    g_a_over_d00: float = 0.13  # far-field activation gap / d00 (0: no far field)
    g_b_over_d00: float = 0.4  # bond installation gap / d00
    density: float = 2556.0  # kg/m^3
    psd: tuple = field(default=MAASTRICHT_PSD)
    scale: float = 1.0  # the upscaling factor S applied so far

    def __post_init__(self):
        for name in (
            "E_bond",
            "kappa_bond",
            "E_mod",
            "kappa",
            "sigma_t",
            "sigma_c",
            "cohesion",
            "u_c_over_d00",
            "theta_c",
            "g_b_over_d00",
            "density",
            "scale",
        ):
            positive("SoftRock", name, getattr(self, name))
        for name in ("mu", "g_a_over_d00"):
            positive("SoftRock", name, getattr(self, name), allow_zero=True)
        pct, d = self.psd
        if len(pct) != len(d) or len(d) < 2:
            raise InputError(
                "SoftRock: 'psd' must be (percent passing, diameters) of equal length."
            )

    @property
    def d00(self):
        """The smallest diameter of the (scaled) PSD, m."""
        return self.scale * float(np.min(self.psd[1]))

    @property
    def u_c(self):
        return self.u_c_over_d00 * self.d00

    @property
    def g_a(self):
        return self.g_a_over_d00 * self.d00

    @property
    def g_b(self):
        return self.g_b_over_d00 * self.d00

    def upscaled(self, S):
        """The same rock with grains S times larger: radii (through the PSD), u_c, g_a and g_b
        scale by S; moduli, strengths and theta_c stay."""
        positive("SoftRock.upscaled", "S", S)
        return replace(self, scale=self.scale * float(S))

    def sizes(self):
        """(percent passing, diameters m) of the PSD with the upscaling applied."""
        return np.asarray(self.psd[0], float), self.scale * np.asarray(self.psd[1], float)
