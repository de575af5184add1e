"""Hexahedral grids for the FDM back-end.

A ``Grid`` is one structured block: node coordinates on an (ni+1, nj+1, nk+1) lattice of
indices mapped to space, faces named by index ("i0", "i1", "j0", ...) and by the aliases its
generator gives them. A ``MultiBlockGrid`` glues blocks whose coincident nodes are merged,
for shapes one block cannot map without a degenerate edge (the octant of a spherical shell).
Both give the FDM back-end the same things: zone connectivity (corner l = di + 2 dj + 4 dk),
zone colours (zones of one colour share no node), face quads, point location, VTK output."""

import math
from functools import cached_property

import numpy as np

from ..errors import InputError
from ..io.vtk import data_array


class Grid:
    """Node coordinates ``x`` (N, 3) for an index lattice of ``shape`` = (ni, nj, nk) zones.
    Node (i, j, k) has flat index i + (ni+1) (j + (nj+1) k), zone (i, j, k) i + ni (j + nj k).
    ``aliases`` maps face names to index faces; ``param`` maps points (p, 3) to approximate
    fractional index coordinates (the start of the search in ``locate_cells``)."""

    def __init__(self, x, shape, aliases, param):
        self.x = np.ascontiguousarray(x, dtype=np.float64)
        self.shape = tuple(int(s) for s in shape)
        self.aliases = dict(aliases)
        self.param = param
        ni, nj, nk = self.shape
        if self.x.shape != ((ni + 1) * (nj + 1) * (nk + 1), 3):
            raise InputError("Grid: node array does not match the zone counts")

    @property
    def n_nodes(self):
        return self.x.shape[0]

    @property
    def n_zones(self):
        ni, nj, nk = self.shape
        return ni * nj * nk

    def node(self, i, j, k):
        ni, nj, _ = self.shape
        return i + (ni + 1) * (j + (nj + 1) * k)

    def _zone_ijk(self):
        ni, nj, nk = self.shape
        z = np.arange(self.n_zones)
        return z % ni, (z // ni) % nj, z // (ni * nj)

    @cached_property
    def zone_nodes(self):
        """(Z, 8) node indices of each zone, corner l = di + 2 dj + 4 dk."""
        I, J, K = self._zone_ijk()
        return np.stack(
            [self.node(I + (l & 1), J + ((l >> 1) & 1), K + ((l >> 2) & 1)) for l in range(8)],
            axis=1,
        ).astype(np.int64)

    @cached_property
    def zone_colors(self):
        """Colour 0..7 by index parity: zones of one colour share no node."""
        I, J, K = self._zone_ijk()
        return ((I % 2) + 2 * (J % 2) + 4 * (K % 2)).astype(np.int64)

    def _face(self, name):
        face = self.aliases.get(name, name)
        if face not in ("i0", "i1", "j0", "j1", "k0", "k1"):
            raise InputError(
                f"FDM grid: no face '{name}'; faces are {sorted(self.aliases)} or i0..k1."
            )
        return face

    @property
    def face_names(self):
        return sorted(self.aliases)

    def face_nodes(self, name):
        """Flat node indices on a named face."""
        return np.unique(self.face_quads(name)[0])

    def face_quads(self, name):
        """Quads (m, 4) of node indices on a face and their outward area vectors (m, 3)."""
        face = self._face(name)
        axis = "ijk".index(face[0])
        hi = face[1] == "1"
        others = [a for a in range(3) if a != axis]
        P, Q = np.meshgrid(
            np.arange(self.shape[others[0]]), np.arange(self.shape[others[1]]), indexing="ij"
        )
        P, Q = P.ravel(), Q.ravel()
        corners = []
        for dp, dq in ((0, 0), (1, 0), (1, 1), (0, 1)):
            idx = [None] * 3
            idx[axis] = np.full(P.size, self.shape[axis] if hi else 0)
            idx[others[0]], idx[others[1]] = P + dp, Q + dq
            corners.append(self.node(*idx))
        idx[axis] = np.full(P.size, self.shape[axis] - 1 if hi else 1)  # the next node layer inside
        inward = self.node(*idx)
        quads = np.stack(corners, axis=1).astype(np.int64)
        X = self.x[quads]
        area = 0.5 * np.cross(X[:, 2] - X[:, 0], X[:, 3] - X[:, 1])
        sign = np.sign(np.einsum("ij,ij->i", area, X[:, 3] - self.x[inward]))
        return quads, area * np.where(sign == 0, 1, sign)[:, None]

    def zone_centres(self):
        return self.x[self.zone_nodes].mean(axis=1)

    def locate_cells(self, pts, pad=0.0):
        """Owning zone (p,) and isoparametric coordinates (p, 3) of each point (in [0, 1] but
        for points of a curved face just outside its facets, or outside the grid by at most
        ``pad`` m: those are extrapolated from the nearest zone); zone -1 for points outside."""
        shape = np.array(self.shape)
        frac = self.param(pts)
        ijk = np.clip(np.floor(frac).astype(np.int64), 0, shape - 1)
        ni, nj, _ = self.shape
        xi = np.clip(frac - ijk, 0.0, 1.0)
        for it in range(5):  # walk to the neighbouring zone while Newton says the point is outside
            cells = ijk[:, 0] + ni * (ijk[:, 1] + nj * ijk[:, 2])
            xi = isoparametric(self.x[self.zone_nodes[cells]], pts, xi)
            step = np.where(xi < -1e-10, -1, np.where(xi > 1 + 1e-10, 1, 0))
            moved = np.clip(ijk + step, 0, shape - 1)
            if it == 4 or np.array_equal(moved, ijk):
                break
            ijk = moved
            xi = np.full_like(xi, 0.5)
        in_zone = np.all((xi > -1e-9) & (xi < 1 + 1e-9), axis=1)
        # a point of the mapped (curved) shape just outside its faceted boundary zone is kept
        # and extrapolated: the grid stands for the curved body
        in_shape = np.all((frac > -1e-9) & (frac < shape + 1e-9), axis=1)
        near = np.zeros_like(in_zone)
        if pad > 0:
            # the nearest point of the zone (xi clipped to it) within pad of the point
            N, _ = trilinear(np.clip(xi, 0.0, 1.0))
            X = np.einsum("pl,pla->pa", N, self.x[self.zone_nodes[cells]])
            near = np.linalg.norm(X - pts, axis=1) <= pad
        xi = np.where(in_zone[:, None], np.clip(xi, 0.0, 1.0), xi)
        return np.where(in_zone | in_shape | near, cells, -1), xi

    def write(self, path, point_data, cell_data):
        """VTK structured grid (.vts) with point and zone arrays."""
        ni, nj, nk = self.shape
        ext = f"0 {ni} 0 {nj} 0 {nk}"
        _write_vtk(
            path,
            "StructuredGrid",
            f'<StructuredGrid WholeExtent="{ext}"><Piece Extent="{ext}">\n',
            self.x,
            point_data,
            cell_data,
            cells=None,
        )


class MultiBlockGrid:
    """Blocks (``Grid``s) glued where their nodes coincide (to ``tol`` times the smallest
    edge). ``faces`` maps a name to a list of (block index, block face name). Zone z of
    block b is zone offset[b] + z here; colours are the blocks' parity colours shifted by 8 b,
    so no two zones of one colour share a node, inside a block or across a seam, and then
    merged where two colours share no node (each colour is one parallel loop of a step)."""

    def __init__(self, blocks, faces, tol=1e-6):
        self.blocks = list(blocks)
        self.faces = {k: list(v) for k, v in faces.items()}
        xs = np.concatenate([b.x for b in self.blocks])
        edge = min(
            np.linalg.norm(np.diff(b.x[b.zone_nodes[:, :2]], axis=1), axis=2).min()
            for b in self.blocks
        )
        key = np.round(xs / (tol * edge)).astype(np.int64)
        _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
        self.x = np.ascontiguousarray(xs[first])
        self.node_offset = np.cumsum([0] + [b.n_nodes for b in self.blocks])
        self.zone_offset = np.cumsum([0] + [b.n_zones for b in self.blocks])
        self.remap = inverse.ravel()
        self.zone_nodes = np.concatenate(
            [self.remap[b.zone_nodes + o] for b, o in zip(self.blocks, self.node_offset)]
        )
        self.zone_colors = _merged_colours(
            self.zone_nodes,
            np.concatenate([b.zone_colors + 8 * k for k, b in enumerate(self.blocks)]),
            self.n_nodes,
        )
        for _name, parts in self.faces.items():
            for b, f in parts:
                self.blocks[b]._face(f)

    @property
    def n_nodes(self):
        return self.x.shape[0]

    @property
    def n_zones(self):
        return int(self.zone_offset[-1])

    @property
    def face_names(self):
        return sorted(self.faces)

    def face_quads(self, name):
        if name not in self.faces:
            raise InputError(f"FDM grid: no face '{name}'; faces are {self.face_names}.")
        quads, areas = [], []
        for b, f in self.faces[name]:
            q, a = self.blocks[b].face_quads(f)
            quads.append(self.remap[q + self.node_offset[b]])
            areas.append(a)
        return np.concatenate(quads), np.concatenate(areas)

    def face_nodes(self, name):
        return np.unique(self.face_quads(name)[0])

    def zone_centres(self):
        return self.x[self.zone_nodes].mean(axis=1)

    def locate_cells(self, pts, pad=0.0):
        cells = np.full(pts.shape[0], -1, np.int64)
        xi = np.full((pts.shape[0], 3), 0.5)
        for b, blk in enumerate(self.blocks):
            todo = np.flatnonzero(cells < 0)
            if todo.size == 0:
                break
            c, x = blk.locate_cells(pts[todo], pad)
            hit = c >= 0
            cells[todo[hit]] = c[hit] + self.zone_offset[b]
            xi[todo[hit]] = x[hit]
        return cells, xi

    def write(self, path, point_data, cell_data):
        """VTK unstructured grid (.vtu) of hexahedra with point and zone arrays."""
        head = (
            f'<UnstructuredGrid><Piece NumberOfPoints="{self.n_nodes}" '
            f'NumberOfCells="{self.n_zones}">\n'
        )
        _write_vtk(
            path, "UnstructuredGrid", head, self.x, point_data, cell_data, cells=self.zone_nodes
        )


def _merged_colours(zone_nodes, colours, n_nodes):
    """Colours renumbered so that each colour in turn joins the first earlier one none of
    whose zones shares a node with its zones (zones of one colour still share no node)."""
    groups = []  # (colour ids, nodes touched)
    for c in np.unique(colours):
        touched = np.zeros(n_nodes, np.bool_)
        touched[zone_nodes[colours == c].ravel()] = True
        for ids, nodes in groups:
            if not np.any(nodes & touched):
                ids.append(c)
                nodes |= touched
                break
        else:
            groups.append(([c], touched))
    out = np.empty_like(colours)
    for g, (ids, _) in enumerate(groups):
        out[np.isin(colours, ids)] = g
    return out


def _check_coords(name, c):
    c = np.asarray(c, dtype=np.float64)
    if c.ndim != 1 or c.size < 2 or np.any(np.diff(c) <= 0):
        raise InputError(
            f"FDM grid: '{name}' must be an increasing array of at least 2 coordinates."
        )
    return c


def box_grid(xs, ys, zs):
    """Tensor-product (optionally graded) box grid; faces x0, x1, y0, y1, z0, z1."""
    xs, ys, zs = _check_coords("xs", xs), _check_coords("ys", ys), _check_coords("zs", zs)
    Z, Y, X = np.meshgrid(zs, ys, xs, indexing="ij")
    x = np.c_[X.ravel(), Y.ravel(), Z.ravel()]

    def param(p):
        out = np.empty_like(p)
        for a, c in enumerate((xs, ys, zs)):
            k = np.clip(np.searchsorted(c, p[:, a]) - 1, 0, c.size - 2)
            out[:, a] = k + (p[:, a] - c[k]) / (c[k + 1] - c[k])
        return out

    aliases = {"x0": "i0", "x1": "i1", "y0": "j0", "y1": "j1", "z0": "k0", "z1": "k1"}
    return Grid(x, (xs.size - 1, ys.size - 1, zs.size - 1), aliases, param)


def graded(a, b, n, ratio=1.0):
    """n cells from a to b, each ``ratio`` times the previous one."""
    if ratio == 1.0:
        return np.linspace(a, b, n + 1)
    w = ratio ** np.arange(n)
    return a + (b - a) * np.concatenate([[0.0], np.cumsum(w) / w.sum()])


def annulus_grid(a, b, h, nr, nt, nz, ratio=1.0):
    """Quarter annulus a <= r <= b, 0 <= theta <= pi/2, 0 <= z <= h (i: r, j: theta, k: z).
    Faces: inner, outer, ysym (theta = 0), xsym (theta = pi/2), bottom, top."""
    rs = graded(a, b, nr, ratio)
    ts = np.linspace(0.0, np.pi / 2, nt + 1)
    zs = np.linspace(0.0, h, nz + 1)
    Z, T, R = np.meshgrid(zs, ts, rs, indexing="ij")
    x = np.c_[(R * np.cos(T)).ravel(), (R * np.sin(T)).ravel(), Z.ravel()]

    def param(p):
        r = np.hypot(p[:, 0], p[:, 1])
        t = np.arctan2(p[:, 1], p[:, 0])
        out = np.empty_like(p)
        for a_, (c, v) in enumerate(((rs, r), (ts, t), (zs, p[:, 2]))):
            k = np.clip(np.searchsorted(c, v) - 1, 0, c.size - 2)
            out[:, a_] = k + (v - c[k]) / (c[k + 1] - c[k])
        return out

    aliases = {
        "inner": "i0",
        "outer": "i1",
        "ysym": "j0",
        "xsym": "j1",
        "bottom": "k0",
        "top": "k1",
    }
    return Grid(x, (nr, nt, nz), aliases, param)


def _quarter_turn(p, k):
    """Points (..., 2) turned by k quarter turns about the origin, exactly (no roundoff)."""
    x, y = p[..., 0], p[..., 1]
    return np.stack([(x, -y, -x, y)[k % 4], (y, x, -y, -x)[k % 4]], axis=-1)


def sector_grid(rs, zs, angle=90.0, nt=8, square=None):
    """Sector of a thick cylinder around the z axis: radii ``rs`` (increasing, m), heights
    ``zs`` (m), 0 <= theta <= ``angle`` degrees (90, 180 or 360) in ``nt`` zones (i: r,
    j: theta, k: z). Faces: outer, bottom, top, for a part sector the symmetry planes ysym
    (theta = 0, the plane y = 0) and sym2 (theta = angle: the plane x = 0 at 90 degrees, y = 0
    at 180), and without ``square`` inner. The full circle glues its seam.

    ``square`` None: rs[0] > 0 is the radius of a hole along the axis. ``square`` = s (m):
    the axis is filled, FLAC's way, by a square block of half-width s in each quarter
    (nt / (2 angle / 90) zones a side, so nt must be a multiple of 2 angle / 90), blended from
    the squares' edges to the circle rs[0] (which must lie beyond their corners, rs[0] >
    1.2 sqrt(2) s) in zone layers about as thick as the circle's zones are wide. Without it
    the zones beside a thin hole are thin slivers, and the stable step is theirs."""
    rs, zs = _check_coords("rs", rs), _check_coords("zs", zs)
    if rs[0] <= 0:
        raise InputError("sector_grid: rs[0] must be > 0 (the axis itself is a degenerate edge).")
    if angle not in (90.0, 180.0, 360.0):
        raise InputError(f"sector_grid: 'angle' must be 90, 180 or 360 degrees, got {angle}.")
    full = angle == 360.0
    if full and nt % 2:
        raise InputError(
            "sector_grid: the full circle needs an even 'nt' (zone colours across the seam)."
        )
    quarters = int(angle // 90)
    n = nt // (2 * quarters)
    if square is not None:
        square = float(square)
        if nt % (2 * quarters):
            raise InputError(
                f"sector_grid: with 'square', nt must be a multiple of {2 * quarters} "
                f"(two square edges a quarter), got {nt}."
            )
        if not 0.0 < 1.2 * math.sqrt(2.0) * square < rs[0]:
            raise InputError(
                f"sector_grid: 'square' must be > 0 with its corners well inside rs[0] "
                f"(square < rs[0] / (1.2 sqrt 2) = {rs[0] / (1.2 * math.sqrt(2.0)):.4g} m), "
                f"got {square:.4g} m."
            )
    ts = np.linspace(0.0, np.radians(angle), nt + 1)
    # the ring's radial layers: (weight of the squares' edges, radius of the circle) each
    if square is None:
        n_blend = 0
    else:
        # layers about as thick as the circle's zones are wide
        n_blend = max(1, int(round((rs[0] - 1.2 * square) / (rs[0] * (ts[1] - ts[0])))))
    layers = [(1.0 - i / n_blend, rs[0]) for i in range(n_blend)] + [(0.0, r) for r in rs]
    circle = np.c_[np.cos(ts), np.sin(ts)]
    if square is not None:
        edge = np.linspace(0.0, square, n + 1)
        quarter = np.r_[
            np.c_[np.full(n + 1, square), edge], np.c_[edge[::-1], np.full(n + 1, square)][1:]
        ]
        inner = np.concatenate(
            [_quarter_turn(quarter, k)[(1 if k else 0) :] for k in range(quarters)]
        )
    else:
        inner = np.zeros_like(circle)
    ring = np.stack([w * inner + (1.0 - w) * r * circle for w, r in layers])  # (i, j, 2)
    nk = zs.size
    x = np.empty((nk, nt + 1, len(layers), 3))
    x[..., :2] = np.transpose(ring, (1, 0, 2))[None]
    x[..., 2] = zs[:, None, None]
    x = x.reshape(-1, 3)
    if full:  # the seam's nodes exactly where the first ones are, so they are merged
        seam = np.tile(np.arange(nt + 1) == nt, (nk, 1))[:, :, None].repeat(len(layers), 2)
        start = np.tile(np.arange(nt + 1) == 0, (nk, 1))[:, :, None].repeat(len(layers), 2)
        x[seam.ravel()] = x[start.ravel()]

    def theta(p):
        t = np.mod(np.arctan2(p[:, 1], p[:, 0]), 2 * np.pi)
        if not full:  # points a hair below theta = 0 belong at the start, not the end
            t = np.where(t > np.radians(0.5 * (angle + 360.0)), t - 2 * np.pi, t)
        return t

    def param(p):
        r, t = np.hypot(p[:, 0], p[:, 1]), theta(p)
        out = np.empty_like(p)
        k = np.clip(np.searchsorted(ts, t) - 1, 0, nt - 1)
        out[:, 1] = k + (t - ts[k]) / (ts[k + 1] - ts[k])
        k = np.clip(np.searchsorted(zs, p[:, 2]) - 1, 0, zs.size - 2)
        out[:, 2] = k + (p[:, 2] - zs[k]) / (zs[k + 1] - zs[k])
        k = np.clip(np.searchsorted(rs, r) - 1, 0, rs.size - 2)
        out[:, 0] = n_blend + k + (r - rs[k]) / (rs[k + 1] - rs[k])
        if square is not None:  # between the squares' edges and rs[0]: by the blend
            tq = np.mod(t, np.pi / 2)
            r_edge = square / np.maximum(np.cos(tq), np.sin(tq))
            blend = np.clip((r - r_edge) / (rs[0] - r_edge), -1.0, None) * n_blend
            out[:, 0] = np.where(r < rs[0], blend, out[:, 0])
        return out

    aliases = {"outer": "i1", "bottom": "k0", "top": "k1"}
    if square is None:
        aliases["inner"] = "i0"
    if not full:
        aliases.update({"ysym": "j0", "sym2": "j1"})
    grid = Grid(x, (len(layers) - 1, nt, zs.size - 1), aliases, param)
    if square is None and not full:
        return grid
    blocks, faces = [grid], {name: [(0, face)] for name, face in aliases.items()}
    if square is not None:
        for q in range(quarters):
            blocks.append(_axis_square(square, n, zs, q))
        for name in ("bottom", "top"):
            faces[name] += [(q + 1, aliases[name]) for q in range(quarters)]
        if not full:
            faces["ysym"].append((1, "j0"))
            faces["sym2"].append((quarters, "i0"))
    return MultiBlockGrid(blocks, faces)


def _axis_square(s, n, zs, q):
    """The square block [0, s]^2 (n x n zones) of quarter q (turned by q quarter turns), over
    the heights zs: its faces j0 and i0 lie on the rays theta = 90 q and 90 (q + 1) degrees."""
    e = np.linspace(0.0, s, n + 1)
    Z, B, A = np.meshgrid(zs, e, e, indexing="ij")
    xy = _quarter_turn(np.stack([A.ravel(), B.ravel()], axis=-1), q)
    x = np.c_[xy, Z.ravel()]

    def param(p):
        a = _quarter_turn(p[:, :2], -q % 4) / s * n
        k = np.clip(np.searchsorted(zs, p[:, 2]) - 1, 0, zs.size - 2)
        kz = k + (p[:, 2] - zs[k]) / (zs[k + 1] - zs[k])
        return np.c_[a, kz]

    return Grid(x, (n, n, zs.size - 1), {"bottom": "k0", "top": "k1"}, param)


def sphere_shell_grid(a, b, nr, nt, ratio=1.0):
    """Octant of a block [0, b]^3 around a spherical cavity of radius a, in three blocks (a
    cubed-sphere octant): block A holds the directions whose A-th component is the largest,
    equiangular in the other two (j, k) and graded radially (i) from the sphere to the cube
    face. Faces: inner (the cavity), outer (x = b, y = b, z = b), xsym, ysym, zsym."""
    if not 0 < a < b:
        raise InputError(f"sphere_shell_grid: need 0 < a < b, got a = {a}, b = {b}.")
    s = graded(0.0, 1.0, nr, ratio)
    t = np.tan(np.linspace(0.0, np.pi / 4, nt + 1))
    blocks = []
    for A in range(3):
        B, C = [c for c in range(3) if c != A]
        V, U, S = np.meshgrid(t, t, s, indexing="ij")
        d = np.zeros(S.shape + (3,))
        d[..., A], d[..., B], d[..., C] = 1.0, U, V
        m = np.linalg.norm(d, axis=-1)[..., None]
        x = ((1 - S[..., None]) * a / m + S[..., None] * b) * d

        def param(p, A=A, B=B, C=C):
            pa = np.where(p[:, A] > 0, p[:, A], 1.0)  # other points are masked below
            u, v = p[:, B] / pa, p[:, C] / pa
            m = np.sqrt(1 + u * u + v * v)
            sr = (np.linalg.norm(p, axis=1) - a) / (b * m - a)
            k = np.clip(np.searchsorted(s, sr) - 1, 0, nr - 1)
            out = np.c_[
                k + (sr - s[k]) / (s[k + 1] - s[k]),
                np.arctan(u) / (np.pi / 4) * nt,
                np.arctan(v) / (np.pi / 4) * nt,
            ]
            return np.where(p[:, A : A + 1] > 0, out, -1.0)

        blocks.append(Grid(x.reshape(-1, 3), (nr, nt, nt), {}, param))
    faces = {
        "inner": [(k, "i0") for k in range(3)],
        "outer": [(k, "i1") for k in range(3)],
        "xsym": [(1, "j0"), (2, "j0")],
        "ysym": [(0, "j0"), (2, "k0")],
        "zsym": [(0, "k0"), (1, "k0")],
    }
    return MultiBlockGrid(blocks, faces)


def _write_vtk(path, kind, head, x, point_data, cell_data, cells):
    parts = [
        '<?xml version="1.0"?>\n',
        f'<VTKFile type="{kind}" version="1.0" byte_order="LittleEndian" header_type="UInt64">\n',
        head,
        "<PointData>\n",
    ]
    parts += [data_array(k, v, v.shape[1] if v.ndim == 2 else None) for k, v in point_data.items()]
    parts += ["</PointData>\n<CellData>\n"]
    parts += [data_array(k, v, v.shape[1] if v.ndim == 2 else None) for k, v in cell_data.items()]
    parts += ["</CellData>\n<Points>\n", data_array("Points", x, 3), "</Points>\n"]
    if cells is not None:
        vtk_order = cells[:, [0, 1, 3, 2, 4, 5, 7, 6]]  # VTK_HEXAHEDRON walks each face round
        parts += [
            "<Cells>\n",
            data_array("connectivity", vtk_order.ravel().astype(np.int64)),
            data_array("offsets", 8 * np.arange(1, cells.shape[0] + 1, dtype=np.int64)),
            data_array("types", np.full(cells.shape[0], 12, np.uint8)),
            "</Cells>\n",
        ]
    parts += [f"</Piece></{kind}>\n</VTKFile>\n"]
    with open(path, "w") as fh:
        fh.write("".join(parts))


def trilinear(xi):
    """Trilinear shape functions (p, 8) and their derivatives (p, 8, 3) at xi (p, 3); corner l = di
    + 2 dj + 4 dk."""
    p = xi.shape[0]
    N = np.empty((p, 8))
    dN = np.empty((p, 8, 3))
    for l in range(8):
        d = np.array([l & 1, (l >> 1) & 1, (l >> 2) & 1])
        f = np.where(d == 1, xi, 1.0 - xi)
        s = np.where(d == 1, 1.0, -1.0)
        N[:, l] = f[:, 0] * f[:, 1] * f[:, 2]
        dN[:, l, 0] = s[0] * f[:, 1] * f[:, 2]
        dN[:, l, 1] = f[:, 0] * s[1] * f[:, 2]
        dN[:, l, 2] = f[:, 0] * f[:, 1] * s[2]
    return N, dN


def isoparametric(X, pts, xi):
    """Newton for the isoparametric coordinates of points (p, 3) in hexahedra X (p, 8, 3),
    starting at xi (p, 3); unclipped, so a point outside its zone shows as xi outside [0, 1]."""
    xi = xi.copy()
    for _ in range(25):
        N, dN = trilinear(xi)
        r = np.einsum("pl,pla->pa", N, X) - pts
        J = np.einsum("plb,pla->pab", dN, X)
        dxi = np.linalg.solve(J, r[..., None])[..., 0]
        xi = np.clip(xi - dxi, -1.0, 2.0)  # far outside, the trilinear map can fold
        if np.abs(dxi).max(initial=0.0) < 1e-14:
            break
    return xi
