"""The pile chamber: a cylinder of rock (radius R, height H, top at z = H) around the pile
axis (the z axis), or a sector of it (``angle`` 90 or 180 degrees from theta = 0), with an
inner DEM region (radius r_dem, from the top down to depth d_dem) and an overlap shell of
thickness t around it. Physical groups: volumes "dem", "overlap", "far"; surfaces "outer"
(r = R), "base" (z = 0), "top" (z = H) and, for a sector, "ysym" (theta = 0, the plane
y = 0) and "sym2" (theta = angle). The mesh size is ``size`` in and near the shell and
grows by ``growth`` per metre outwards."""

import argparse
import math

from meshes.common import add_groups, build_once, finish, gmsh_model, mesh_path, size_field


def build(
    R=0.02,
    H=0.03,
    r_dem=0.004,
    d_dem=0.012,
    t=0.002,
    size=0.001,
    growth=0.3,
    order=1,
    path=None,
    comm=None,
    angle=360.0,
):
    """Write the mesh and return its path (lengths in m, angle in degrees)."""
    if not (0 < r_dem < r_dem + t < R and 0 < d_dem < d_dem + t < H):
        raise ValueError(
            "pile_chamber: need 0 < r_dem < r_dem + t < R and 0 < d_dem < d_dem + t < H"
        )
    if angle not in (90.0, 180.0, 360.0):
        raise ValueError(f"pile_chamber: 'angle' must be 90, 180 or 360 degrees, got {angle}")
    params = dict(R=R, H=H, r_dem=r_dem, d_dem=d_dem, t=t, size=size, growth=growth, order=order)
    if angle != 360.0:
        params["angle"] = angle  # keeps the full chamber's file name as it was
    a = math.radians(angle)
    path = path or mesh_path("pile_chamber", params)

    def make(p):
        with gmsh_model("pile_chamber") as gmsh:
            occ = gmsh.model.occ
            rock = occ.addCylinder(0, 0, 0, 0, 0, H, R, angle=a)
            shell = occ.addCylinder(0, 0, H - d_dem - t, 0, 0, d_dem + t, r_dem + t, angle=a)
            core = occ.addCylinder(0, 0, H - d_dem, 0, 0, d_dem, r_dem, angle=a)
            out, pieces = occ.fragment([(3, rock)], [(3, shell), (3, core)])
            occ.synchronize()
            # the fragment map says which input each piece came from (volumes alone can tie)
            core_tags = {tag for _, tag in pieces[2]}
            shell_tags = {tag for _, tag in pieces[1]} - core_tags
            groups = {"dem": [], "overlap": [], "far": []}
            for dim, tag in out:
                if dim == 3:
                    groups[
                        "dem" if tag in core_tags else "overlap" if tag in shell_tags else "far"
                    ].append(tag)
            add_groups(gmsh, 3, groups)
            faces = {"outer": [], "base": [], "top": []}
            if angle != 360.0:
                faces.update({"ysym": [], "sym2": []})
            for dim, tag in gmsh.model.getBoundary(
                [(3, v) for v in sum(groups.values(), [])], oriented=False
            ):
                x, y, z = occ.getCenterOfMass(dim, tag)
                if abs(z) < 1e-9 * H:
                    faces["base"].append(tag)
                elif abs(z - H) < 1e-9 * H:
                    faces["top"].append(tag)
                elif angle != 360.0 and abs(y) < 1e-9 * R and x > 0:
                    faces["ysym"].append(tag)
                elif angle != 360.0 and abs(x * math.sin(a) - y * math.cos(a)) < 1e-9 * R:
                    faces["sym2"].append(tag)
                else:
                    faces["outer"].append(tag)
            add_groups(gmsh, 2, faces)

            def lc(x, y, z):
                dr = max(math.hypot(x, y) - (r_dem + t), 0.0)
                dz = max((H - d_dem - t) - z, 0.0)
                return size + growth * math.hypot(dr, dz)

            size_field(gmsh, lc)
            finish(gmsh, p, order)

    return build_once(path, make, comm)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for k, v in dict(
        R=0.02, H=0.03, r_dem=0.004, d_dem=0.012, t=0.002, size=0.001, growth=0.3
    ).items():
        ap.add_argument(f"--{k}", type=float, default=v)
    ap.add_argument("--order", type=int, default=1)
    ap.add_argument(
        "--angle", type=float, default=360.0, help="sector angle, degrees (90, 180, 360)"
    )
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    print(
        build(a.R, a.H, a.r_dem, a.d_dem, a.t, a.size, a.growth, a.order, path=a.out, angle=a.angle)
    )
