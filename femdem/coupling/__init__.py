"""The overlap zone between the DEM core and the continuum far field (the only layer that
knows both sides): geometry and weights (overlap.py) and the coupled driver (driver.py)."""

from .driver import Coupling
from .overlap import Overlap, box_core, cylinder_core, halfspace_core

__all__ = ["Coupling", "Overlap", "box_core", "cylinder_core", "halfspace_core"]
