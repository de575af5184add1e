"""Graded samples (particle refinement): fine grains where the scene needs them, coarser ones
where the rock only deforms elastically, so the grain count falls where detail is not needed.

A grade maps a position to a factor g >= 1 on a sample's upscaling S: a grain placed at x is
drawn from the PSD times S g(x), and carries g as its ``Particles.length_scale``, so its
grain-size lengths (u_c, g_a, g_b: the upscaling rule of docs/theory.md) are the rock's times
g. A pair of grains i, j takes the mean (g_i + g_j) / 2 (the mixing rule; docs/softrock.md
says why and how it was checked). Moduli and strengths do not depend on S, so they need no
rule. Grains are placed with a number density proportional to g^-3, so every part of the
sample has the same porosity.

Two shapes: ``RadialGrade`` about a vertical axis (the pile: fine within ``r_fine`` of the
axis) and ``PlanarGrade`` across a plane (the graded cube that checks the rule). Both ramp
linearly over ``ramp`` (m) from 1 to ``ratio``, a step when ``ramp`` is 0.
"""

from dataclasses import asdict, dataclass

import numpy as np

from ..errors import InputError


def _ramp(distance, start, ramp, ratio):
    """1 before ``start``, ``ratio`` beyond ``start + ramp``, linear between (m)."""
    if ramp == 0.0:
        return np.where(distance <= start, 1.0, ratio)
    t = np.clip((distance - start) / ramp, 0.0, 1.0)
    return 1.0 + (ratio - 1.0) * t


def _check(owner, ratio, ramp, **lengths):
    if not (isinstance(ratio, (int, float)) and 1.0 <= ratio <= 8.0):
        raise InputError(
            f"{owner}: 'ratio' (S_max / S_min) must be a number in [1, 8], got {ratio!r}."
        )
    for name, value in {"ramp": ramp, **lengths}.items():
        if not (isinstance(value, (int, float)) and np.isfinite(value) and value >= 0.0):
            raise InputError(f"{owner}: '{name}' must be a length >= 0 in m, got {value!r}.")


@dataclass(frozen=True)
class RadialGrade:
    """Grains at the sample's S within ``r_fine`` (m) of the vertical axis through
    ``centre`` (x, y in m), ``ratio`` times larger beyond ``r_fine + ramp``, linear between.

    Parameters
    ----------
    ratio : float
        S_max / S_min, in [1, 8].
    r_fine : float
        Radius of the fine core, m.
    ramp : float
        Width of the transition, m (0: a step).
    centre : (float, float), optional
        The axis, m (default the z axis).
    """

    ratio: float
    r_fine: float
    ramp: float
    centre: tuple = (0.0, 0.0)

    def __post_init__(self):
        _check("RadialGrade", self.ratio, self.ramp, r_fine=self.r_fine)

    def factor(self, x):
        """g at the positions ``x`` (m, (n, 3))."""
        x = np.asarray(x, float)
        rho = np.hypot(x[:, 0] - self.centre[0], x[:, 1] - self.centre[1])
        return _ramp(rho, self.r_fine, self.ramp, float(self.ratio))

    def describe(self):
        return {"kind": "radial", **asdict(self), "centre": list(self.centre)}


@dataclass(frozen=True)
class PlanarGrade:
    """Grains at the sample's S where x[axis] <= ``start`` (m), ``ratio`` times larger beyond
    ``start + ramp``, linear between.

    Parameters
    ----------
    ratio : float
        S_max / S_min, in [1, 8].
    start : float
        Where the transition starts along ``axis``, m.
    ramp : float
        Width of the transition, m (0: a step).
    axis : int, optional
        0, 1 or 2 (default 0).
    """

    ratio: float
    start: float
    ramp: float
    axis: int = 0

    def __post_init__(self):
        _check("PlanarGrade", self.ratio, self.ramp)
        if self.axis not in (0, 1, 2):
            raise InputError(f"PlanarGrade: 'axis' must be 0, 1 or 2, got {self.axis!r}.")
        if not np.isfinite(self.start):
            raise InputError(f"PlanarGrade: 'start' must be finite (m), got {self.start!r}.")

    def factor(self, x):
        x = np.asarray(x, float)
        return _ramp(x[:, self.axis], float(self.start), self.ramp, float(self.ratio))

    def describe(self):
        return {"kind": "planar", **asdict(self)}


def pair_scale(length_scale, i, j):
    """The mixing rule: a pair's factor on the rock's lengths, (g_i + g_j) / 2."""
    return 0.5 * (length_scale[i] + length_scale[j])
