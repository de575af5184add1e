"""femdem: a multiscale DEM-continuum framework for geomechanics.

Layers (imports point downwards only): ``coupling`` -> ``continuum`` / ``dem`` -> ``io``.
SI units throughout.
"""

__version__ = "0.1.0"

import os as _os

# Numba's TBB layer slowed down step after step in our measurements (2-core machine, many
# short parallel regions); OpenMP stays flat. An explicit NUMBA_THREADING_LAYER wins.
if "NUMBA_THREADING_LAYER" not in _os.environ:
    import numba as _numba

    _numba.config.THREADING_LAYER_PRIORITY = ["omp", "tbb", "workqueue"]
