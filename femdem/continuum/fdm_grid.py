"""Structured hexahedral grids for the FDM back-end: node coordinates on an (ni+1, nj+1, nk+1)
lattice of indices, mapped to space. Faces are named by index ("i0", "i1", "j0", ...) and
by the aliases each generator gives them."""

import numpy as np

from ..errors import InputError


class Grid:
    """Node coordinates ``x`` (N, 3) for an index lattice of ``shape`` = (ni, nj, nk) zones.
    Node (i, j, k) has flat index i + (ni+1) (j + (nj+1) k). ``aliases`` maps face names to
    index faces; ``param`` maps points to fractional index coordinates (for point location)."""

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

    def face_nodes(self, name):
        """Flat node indices on a named face."""
        face = self.aliases.get(name, name)
        if face not in ("i0", "i1", "j0", "j1", "k0", "k1"):
            raise InputError(f"FDM grid: no face '{name}'; faces are {sorted(self.aliases)} or i0..k1.")
        ni, nj, nk = self.shape
        I, J, K = np.meshgrid(np.arange(ni + 1), np.arange(nj + 1), np.arange(nk + 1), indexing="ij")
        axis = "ijk".index(face[0])
        val = 0 if face[1] == "0" else self.shape[axis]
        sel = (I, J, K)[axis] == val
        return np.sort(self.node(I[sel], J[sel], K[sel]))

    def zone_centres(self):
        ni, nj, nk = self.shape
        X = self.x.reshape(nk + 1, nj + 1, ni + 1, 3)
        c = sum(X[dk:nk + dk, dj:nj + dj, di:ni + di] for di in (0, 1) for dj in (0, 1) for dk in (0, 1)) / 8.0
        return c.reshape(-1, 3)  # zone (i, j, k) at i + ni (j + nj k)


def _check_coords(name, c):
    c = np.asarray(c, dtype=np.float64)
    if c.ndim != 1 or c.size < 2 or np.any(np.diff(c) <= 0):
        raise InputError(f"FDM grid: '{name}' must be an increasing array of at least 2 coordinates.")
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

    aliases = {"inner": "i0", "outer": "i1", "ysym": "j0", "xsym": "j1", "bottom": "k0", "top": "k1"}
    return Grid(x, (nr, nt, nz), aliases, param)
