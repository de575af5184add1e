"""gmsh scripts (Python API) that build tagged .msh files from parameters.

Each module has ``build(..., path)`` (writes the .msh on rank 0, reuses a file built with
the same parameters) and a command line (``python meshes/<name>.py --help``).
``load(path, comm)`` reads any of them into dolfinx (a MeshData with physical groups).
"""

from .common import load, mesh_path

__all__ = ["load", "mesh_path"]
