"""A rectangular prism [0, L] x [0, a] x [0, a] (one-dimensional wave tests, patch tests).
Physical groups: volume "solid"; faces "x0", "x1", "y0", "y1", "z0", "z1"."""

import argparse

from meshes.common import build_once, finish, gmsh_model, mesh_path


def build(length=1.0, width=1.0, size=0.25, order=1, structured=False, path=None, comm=None):
    """Write the mesh (element size ``size`` m) and return its path. ``structured``: a
    transfinite grid of round(extent / size) cells a side, each cube cut into tetrahedra
    (nodes on the lattice points, as the h = d wave tests need)."""
    params = dict(length=length, width=width, size=size, order=order)
    if structured:
        params["structured"] = True
    path = path or mesh_path("prism", params)

    def make(p):
        with gmsh_model("prism") as gmsh:
            occ = gmsh.model.occ
            vol = occ.addBox(0, 0, 0, length, width, width)
            occ.synchronize()
            names = {}
            for dim, tag in gmsh.model.getBoundary([(3, vol)], oriented=False):
                c = occ.getCenterOfMass(dim, tag)
                for axis, ext in enumerate((length, width, width)):
                    if abs(c[axis]) < 1e-9 * ext:
                        names["xyz"[axis] + "0"] = tag
                    elif abs(c[axis] - ext) < 1e-9 * ext:
                        names["xyz"[axis] + "1"] = tag
            gmsh.model.addPhysicalGroup(3, [vol], name="solid")
            for name in sorted(names):
                gmsh.model.addPhysicalGroup(2, [names[name]], name=name)
            gmsh.option.setNumber("Mesh.MeshSizeMax", size)
            gmsh.option.setNumber("Mesh.MeshSizeMin", size)
            if structured:
                for _dim, tag in gmsh.model.getEntities(1):
                    a, b = gmsh.model.getParametrizationBounds(1, tag)
                    p0 = gmsh.model.getValue(1, tag, [a[0]])
                    p1 = gmsh.model.getValue(1, tag, [b[0]])
                    n = max(1, round(sum((u - v) ** 2 for u, v in zip(p0, p1)) ** 0.5 / size))
                    gmsh.model.mesh.setTransfiniteCurve(tag, n + 1)
                for _dim, tag in gmsh.model.getEntities(2):
                    gmsh.model.mesh.setTransfiniteSurface(tag)
                gmsh.model.mesh.setTransfiniteVolume(vol)
            finish(gmsh, p, order)

    return build_once(path, make, comm)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--length", type=float, default=1.0)
    ap.add_argument("--width", type=float, default=1.0)
    ap.add_argument("--size", type=float, default=0.25)
    ap.add_argument("--order", type=int, default=1)
    ap.add_argument("--structured", action="store_true")
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    print(build(a.length, a.width, a.size, a.order, a.structured, a.out))
