"""femdem: a multiscale DEM-continuum framework for geomechanics.

Layers (imports point downwards only): ``coupling`` -> ``continuum`` / ``dem`` -> ``io``.
SI units throughout.
"""

__version__ = "0.1.0"

from .numba_setup import configure  # noqa: E402,F401  (Numba's threads and threading layer, one call)
