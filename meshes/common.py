"""What the mesh scripts share: gmsh session, file naming by parameters, reading into dolfinx."""

import contextlib
import hashlib
import json
import os


def mesh_path(name, params, folder=None):
    """A file name that changes whenever a parameter does, in ``folder`` (default: the meshes
    folder of femdem's cache, ``$FEMDEM_CACHE/meshes``, results/meshes without it)."""
    if folder is None:
        folder = os.path.join(os.environ.get("FEMDEM_CACHE") or "results", "meshes")
    key = hashlib.sha1(json.dumps(params, sort_keys=True).encode()).hexdigest()[:10]
    return os.path.join(folder, f"{name}_{key}.msh")


@contextlib.contextmanager
def gmsh_model(name):
    import gmsh

    gmsh.initialize(["-noenv"], readConfigFiles=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add(name)
        yield gmsh
    finally:
        gmsh.finalize()


def add_groups(gmsh, dim, groups):
    """Physical groups of dimension ``dim`` from a dict name -> list of entity tags."""
    for name, tags in groups.items():
        gmsh.model.addPhysicalGroup(dim, sorted(set(tags)), name=name)


def size_field(gmsh, size_of_point):
    """Element size from a function of position alone (m), nothing from points or curvature."""
    gmsh.model.mesh.setSizeCallback(lambda dim, tag, x, y, z, lc: size_of_point(x, y, z))
    gmsh.option.setNumber("Mesh.MeshSizeExtendFromBoundary", 0)
    gmsh.option.setNumber("Mesh.MeshSizeFromPoints", 0)
    gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", 0)


def finish(gmsh, path, order):
    """Mesh in 3-D at the given order and write ``path``."""
    gmsh.model.mesh.generate(3)
    if order > 1:
        gmsh.model.mesh.setOrder(order)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = path + ".part.msh"
    gmsh.write(tmp)
    os.replace(tmp, path)  # never leave a half-written mesh under the real name


def build_once(path, make, comm=None):
    """Run ``make(path)`` on rank 0 if the file does not exist yet; every rank waits for it."""
    rank = comm.rank if comm is not None else 0
    if rank == 0 and not os.path.exists(path):
        make(path)
    if comm is not None:
        comm.Barrier()
    return path


def load(path, comm):
    """Read a .msh into dolfinx on ``comm``: a MeshData (mesh, cell_tags, facet_tags,
    physical_groups)."""
    import dolfinx_solver  # noqa: F401
    from dolfinx.io import gmsh as dgmsh

    return dgmsh.read_from_msh(path, comm, rank=0, gdim=3)
