"""The overlap zone from geometry: the DEM core, the shell around it, the weights.

A core is described by its signed "depth" function: depth(x) (m) is the distance of x
outside the core's surface (negative inside). The shell is 0 < depth < thickness. The
continuum weight w is 0 in the core, ramps across the shell and is 1 beyond; the DEM
weight of a shell particle is 1 - w at its centre.
"""

import numpy as np

from ..errors import InputError, positive


def box_core(lo, hi):
    """Core = the box lo <= x <= hi; depth in the max-norm, so shells are slabs of constant
    thickness (square edges)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    if lo.shape != (3,) or hi.shape != (3,) or np.any(hi <= lo):
        raise InputError("box_core: 'lo' and 'hi' must be 3-vectors with hi > lo.")
    return lambda x: np.max(np.maximum(lo - x, x - hi), axis=1)


def halfspace_core(point, normal):
    """Core = the half-space on the side of ``normal`` from ``point`` (e.g. a DEM bar end)."""
    point, normal = np.asarray(point, float), np.asarray(normal, float)
    normal = normal / np.linalg.norm(normal)
    return lambda x: -(x - point) @ normal


def cylinder_core(radius, z_bottom, z_top=np.inf, axis_xy=(0.0, 0.0)):
    """Core = a vertical cylinder of ``radius`` from z_bottom to z_top (the pile's DEM region)."""
    positive("cylinder_core", "radius", radius)
    cx, cy = axis_xy

    def depth(x):
        r = np.hypot(x[:, 0] - cx, x[:, 1] - cy)
        return np.maximum(np.maximum(r - radius, z_bottom - x[:, 2]), x[:, 2] - z_top)

    return depth


class Overlap:
    """Core ``depth`` function, shell ``thickness`` (m) and the floor ``w_min`` of the
    continuum weight inside the shell (0 <= w_min < 1; a floor keeps explicit continuum steps
    from shrinking where w -> 0)."""

    def __init__(self, depth, thickness, w_min=0.0):
        if not callable(depth):
            raise InputError(
                "Overlap: 'depth' must be a function of points (n, 3), e.g. box_core(lo, hi)."
            )
        self.depth = depth
        self.thickness = positive("Overlap", "thickness", thickness)
        if not 0.0 <= w_min < 1.0:
            raise InputError(f"Overlap: 'w_min' must lie in [0, 1), got {w_min}.")
        self.w_min = float(w_min)

    def _d(self, x):
        return self.depth(np.asarray(x, float).reshape(-1, 3))

    def in_shell(self, x):
        d = self._d(x)
        return (d > 0.0) & (d < self.thickness)

    def in_core(self, x):
        return self._d(x) <= 0.0

    def ramp(self, x):
        """Continuum weight for the bridging scheme: 0 in the core, w_min + (1 - w_min) s across
        the shell (s = depth / thickness), 1 beyond."""
        d = self._d(x)
        s = np.clip(d / self.thickness, 0.0, 1.0)
        return np.where(d <= 0.0, 0.0, self.w_min + (1.0 - self.w_min) * s)

    def step(self, x):
        """Continuum weight for the layer scheme: 0 in the core, 1 elsewhere."""
        return np.where(self._d(x) <= 0.0, 0.0, 1.0)
