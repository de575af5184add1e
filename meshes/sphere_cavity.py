"""One octant of a cube [0, b]^3 with a spherical cavity of radius a at the origin (the
pressurised-cavity test). Physical groups: volume "solid"; surfaces "cavity", "outer" (the
three faces x = b, y = b, z = b), "xsym", "ysym", "zsym" (the planes x = 0, y = 0, z = 0)."""

import argparse
import math

from meshes.common import add_groups, build_once, finish, gmsh_model, mesh_path, size_field


def build(a=1.0, b=8.0, size=0.2, growth=0.25, order=1, path=None, comm=None):
    """Element size ``size`` at the cavity, growing by ``growth`` per unit distance outwards."""
    params = dict(a=a, b=b, size=size, growth=growth, order=order)
    path = path or mesh_path("sphere_cavity", params)

    def make(p):
        with gmsh_model("sphere_cavity") as gmsh:
            occ = gmsh.model.occ
            box = occ.addBox(0, 0, 0, b, b, b)
            ball = occ.addSphere(0, 0, 0, a)
            vol, _ = occ.cut([(3, box)], [(3, ball)])
            occ.synchronize()
            tags = {"cavity": [], "outer": [], "xsym": [], "ysym": [], "zsym": []}
            for dim, tag in gmsh.model.getBoundary(vol, oriented=False):
                c = occ.getCenterOfMass(dim, tag)
                if max(c) > b * (1 - 1e-9):
                    tags["outer"].append(tag)
                elif abs(c[0]) < 1e-9 * b:
                    tags["xsym"].append(tag)
                elif abs(c[1]) < 1e-9 * b:
                    tags["ysym"].append(tag)
                elif abs(c[2]) < 1e-9 * b:
                    tags["zsym"].append(tag)
                else:
                    tags["cavity"].append(tag)
            add_groups(gmsh, 3, {"solid": [v[1] for v in vol]})
            add_groups(gmsh, 2, tags)
            size_field(
                gmsh, lambda x, y, z: size + growth * max(math.sqrt(x * x + y * y + z * z) - a, 0.0)
            )
            finish(gmsh, p, order)

    return build_once(path, make, comm)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for k, v in dict(a=1.0, b=8.0, size=0.2, growth=0.25).items():
        ap.add_argument(f"--{k}", type=float, default=v)
    ap.add_argument("--order", type=int, default=1)
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    print(build(a.a, a.b, a.size, a.growth, a.order, a.out))
