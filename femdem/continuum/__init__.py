"""The continuum far field behind one interface (base.Continuum); back-ends by name.

Sign convention of this layer: tension-positive stresses (continuum mechanics), forces in N
on nodes, displacements in m. The coupling layer converts from the DEM's compression-positive
contact forces.
"""


def make(name, *args, **kwargs):
    """Build a back-end by name: "fem" (dolfinx, on a gmsh MeshData) or "fdm" (our FLAC-style
    grid, on a ``fdm_grid.Grid`` or ``MultiBlockGrid``)."""
    if name == "fem":
        from .fem import FEMContinuum
        return FEMContinuum(*args, **kwargs)
    if name == "fdm":
        from .fdm import FDMContinuum
        return FDMContinuum(*args, **kwargs)
    from ..errors import InputError
    raise InputError(f"unknown continuum back-end '{name}'; choose 'fem' or 'fdm'")
