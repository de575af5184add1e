"""The continuum far field behind one interface (base.Continuum); back-ends by name.

Sign convention of this layer: tension-positive stresses (continuum mechanics), forces in N
on nodes, displacements in m. The coupling layer converts from the DEM's compression-positive
contact forces.
"""

import importlib

# name -> "module:Class" (imported when first made, so a back-end's stack loads only if used)
BACKENDS = {"fem": "femdem.continuum.fem:FEMContinuum", "fdm": "femdem.continuum.fdm:FDMContinuum"}


def register(name, backend):
    """Add a back-end under ``name``: a ``base.Continuum`` subclass or "module:Class"."""
    BACKENDS[str(name)] = backend


def backend_class(name):
    """The class registered under ``name`` (InputError naming the known ones otherwise)."""
    if name not in BACKENDS:
        from ..errors import InputError

        raise InputError(
            f"unknown continuum back-end {name!r}; choose one of {', '.join(sorted(BACKENDS))} "
            "(or add one with femdem.continuum.register)"
        )
    cls = BACKENDS[name]
    if isinstance(cls, str):
        module, attr = cls.split(":")
        cls = getattr(importlib.import_module(module), attr)
    return cls


def make(name, *args, **kwargs):
    """Build a back-end by name: "fem" (dolfinx, on a gmsh MeshData), "fdm" (our FLAC-style
    grid, on a ``fdm_grid.Grid`` or ``MultiBlockGrid``), or one added by ``register``."""
    return backend_class(name)(*args, **kwargs)
