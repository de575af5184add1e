"""Quarter of a thick-walled cylinder a <= r <= b, height h, for the Lame problem (plane strain
by rollers on top and bottom). Physical groups: volume "solid"; surfaces "inner", "outer",
"xsym" (the x = 0 plane), "ysym" (y = 0), "bottom", "top"."""

import argparse
import math

from meshes.common import add_groups, build_once, finish, gmsh_model, mesh_path, size_field


def build(a=1.0, b=2.0, h=0.25, size=0.2, order=1, path=None, comm=None):
    """Write the mesh (element size ``size`` m at the inner radius, graded to 2x at the outer) and
    return its path."""
    params = dict(a=a, b=b, h=h, size=size, order=order)
    path = path or mesh_path("thick_cylinder", params)

    def make(p):
        with gmsh_model("thick_cylinder") as gmsh:
            occ = gmsh.model.occ
            outer = occ.addCylinder(0, 0, 0, 0, 0, h, b, angle=math.pi / 2)
            inner = occ.addCylinder(0, 0, 0, 0, 0, h, a, angle=math.pi / 2)
            vol, _ = occ.cut([(3, outer)], [(3, inner)])
            occ.synchronize()
            tags = {"inner": [], "outer": [], "xsym": [], "ysym": [], "bottom": [], "top": []}
            for dim, tag in gmsh.model.getBoundary(vol, oriented=False):
                x, y, z = occ.getCenterOfMass(dim, tag)
                r = math.hypot(x, y)
                if abs(z) < 1e-9 * h:
                    tags["bottom"].append(tag)
                elif abs(z - h) < 1e-9 * h:
                    tags["top"].append(tag)
                elif abs(x) < 1e-9 * b:
                    tags["xsym"].append(tag)
                elif abs(y) < 1e-9 * b:
                    tags["ysym"].append(tag)
                elif r < 0.5 * (a + b):
                    tags["inner"].append(tag)
                else:
                    tags["outer"].append(tag)
            add_groups(gmsh, 3, {"solid": [v[1] for v in vol]})
            add_groups(gmsh, 2, tags)
            size_field(gmsh, lambda x, y, z: size * (1 + (math.hypot(x, y) - a) / (b - a)))
            finish(gmsh, p, order)

    return build_once(path, make, comm)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for k, v in dict(a=1.0, b=2.0, h=0.25, size=0.2).items():
        ap.add_argument(f"--{k}", type=float, default=v)
    ap.add_argument("--order", type=int, default=1)
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    print(build(a.a, a.b, a.h, a.size, a.order, a.out))
