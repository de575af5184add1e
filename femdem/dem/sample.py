"""Bonded-rock samples: grain sizes from a size distribution, a box or an upright cylinder
filled to a target porosity by radius expansion, bonds installed by gap, floating grains
removed, coordination numbers, and the sample saved and reloaded.

Choices (the paper is silent): a PSD is read as percent passing by mass (the usual sieve
convention), so diameters are drawn from the mass distribution and thinned by (d_min/d)^3
to number frequencies. Radius expansion follows the authors' workflow: grains placed at
random at 1/1.6 of their size, grown to full size in 10 stages between frictionless walls
with local damping 0.05, then settled. The solid volume is set by the target porosity, so
the porosity reached is the target less the overlaps the packing keeps; it is measured
(sphere volumes minus pair lenses and wall caps) and reported. A cylinder (the paper's
1.2 x 2.4 mm sample) is the box's inscribed upright cylinder: the x and y sides of the box
are its diameter, a cylindrical wall bounds it, and the part of a grain beyond that wall is
counted as a plane cap at the grain's distance from it (exact as grain / cylinder radius -> 0;
at 1 : 8 it errs by under 1 % of the cap, which is itself a small part of the solid).
"""

import json

import numpy as np

from ..errors import InputError, positive
from ..io.atomic import write_atomically
from .grading import pair_scale
from .laws import LinearLaw
from .neighbours import build_list
from .particles import Particles
from .simulation import Simulation
from .softrock.calibration import MAASTRICHT_PSD
from .walls import Cylinder, Plane


def draw_diameters(n, psd=MAASTRICHT_PSD, scale=1.0, rng=None):
    """``n`` diameters (m) whose mass distribution follows ``psd`` = (percent passing,
    diameters), every diameter times ``scale`` (the upscaling factor S)."""
    pct, d = (np.asarray(a, float) for a in psd)
    if (
        pct.shape != d.shape
        or pct.size < 2
        or np.any(np.diff(pct) <= 0)
        or np.any(np.diff(d) < 0)
        or pct[0] != 0
        or pct[-1] != 100
        or d[0] <= 0
    ):
        raise InputError(
            "draw_diameters: 'psd' must be (percent passing 0..100 increasing, diameters > 0 "
            "non-decreasing), e.g. femdem.dem.sample.MAASTRICHT_PSD."
        )
    rng = rng or np.random.default_rng()
    out = []
    while sum(len(o) for o in out) < n:
        cand = np.interp(rng.uniform(0, 100, 4 * n), pct, d)
        out.append(cand[rng.uniform(size=cand.size) < (d[0] / cand) ** 3])
    return scale * np.concatenate(out)[:n]


def _lens(r1, r2, dist):
    """Volume of the lens two overlapping spheres share (m^3)."""
    h = r1 + r2 - dist
    return np.pi * h * h * (dist * dist + 2 * dist * (r1 + r2) - 3 * (r1 - r2) ** 2) / (12 * dist)


def solid_volume(x, r, heights=()):
    """Volume of the union of spheres (m^3) cut by planes: sphere volumes less pair lenses
    and the caps beyond each plane; ``heights`` holds, per plane, every centre's distance
    from it (positive on the kept side)."""
    solid = float(np.sum(4.0 / 3.0 * np.pi * r**3))
    row_start, nbr, _, _ = build_list(x, r, 0.0)
    i = np.repeat(np.arange(r.size), np.diff(row_start))
    dist = np.linalg.norm(x[nbr] - x[i], axis=1)
    over = dist < r[i] + r[nbr]
    solid -= float(np.sum(_lens(r[i][over], r[nbr][over], dist[over])))
    for h in heights:
        c = np.clip(r - h, 0.0, None)  # cap height beyond the plane
        solid -= float(np.sum(np.pi * c * c * (3 * r - c) / 3.0))
    return solid


def _cylinder_of(lo, hi):
    """(centre (2), radius) of the upright cylinder inscribed in the box lo..hi."""
    return 0.5 * (lo[:2] + hi[:2]), 0.5 * float(hi[0] - lo[0])


def measured_porosity(x, r, lo, hi, shape="box"):
    """1 - (solid volume in the sample) / (sample volume): sphere volumes minus pair lenses
    and the caps that stick out through the faces; ``shape`` "box" (lo..hi) or "cylinder"
    (the upright cylinder inscribed in it)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    if shape == "cylinder":
        c, R = _cylinder_of(lo, hi)
        heights = [x[:, 2] - lo[2], hi[2] - x[:, 2], R - np.hypot(x[:, 0] - c[0], x[:, 1] - c[1])]
        volume = np.pi * R * R * float(hi[2] - lo[2])
    else:
        heights = [h for a in range(3) for h in (x[:, a] - lo[a], hi[a] - x[:, a])]
        volume = float(np.prod(hi - lo))
    return 1.0 - solid_volume(x, r, heights) / volume


def coordination(x, r, bonded, g_a, length_scale=None):
    """Mean contacts per grain (2 x pairs / grains) of grains at ``x``, radii ``r`` (m) with
    the bonded pairs ``bonded`` ((k, 2) rows): "bonds"; "touching", unbonded pairs that
    overlap; "far_field", unbonded pairs apart by at most ``g_a`` (m; in a graded sample
    times the pair's scale from the grains' ``length_scale``) without touching (they carry
    compression under the soft-rock law); "floating", the fraction of grains with none."""
    n = r.size
    ls = np.ones(n) if length_scale is None else np.asarray(length_scale, float)
    row_start, nbr, _, _ = build_list(x, r, g_a * float(ls.max()) + 1e-300)
    i = np.repeat(np.arange(n), np.diff(row_start))
    j = nbr.astype(np.int64)
    gap = np.linalg.norm(x[j] - x[i], axis=1) - r[i] - r[j]
    g_a = g_a * pair_scale(ls, i, j)
    bonded = np.asarray(bonded, np.int64).reshape(-1, 2)
    key = np.minimum(i, j) * n + np.maximum(i, j)
    is_bond = np.isin(
        key, np.minimum(bonded[:, 0], bonded[:, 1]) * n + np.maximum(bonded[:, 0], bonded[:, 1])
    )
    touching = ~is_bond & (gap <= 0.0)
    far = ~is_bond & (gap > 0.0) & (gap <= g_a)
    linked = np.zeros(n, bool)
    linked[bonded.ravel()] = True
    linked[i[touching | far]] = True
    linked[j[touching | far]] = True
    return {
        "bonds": 2.0 * len(bonded) / n,
        "touching": 2.0 * int(touching.sum()) / n,
        "far_field": 2.0 * int(far.sum()) / n,
        "floating": float(1.0 - linked.mean()),
    }


class Sample:
    """Grains (positions ``x``, radii ``r``, m) in the box ``lo``..``hi`` (or, with
    ``meta["shape"] == "cylinder"``, the upright cylinder inscribed in it) with the porosity
    measured, and the bonded pairs (``bonds``: (k, 2) indices) once installed. A graded
    sample's grains carry ``length_scale`` (``femdem.dem.grading``; 1 for every grain of a
    uniform one)."""

    def __init__(self, x, r, lo, hi, porosity, meta=None, bonds=None, length_scale=None):
        self.x, self.r = np.asarray(x, float), np.asarray(r, float)
        self.length_scale = (
            np.ones(self.r.size) if length_scale is None else np.asarray(length_scale, float)
        )
        if self.length_scale.shape != self.r.shape:
            raise InputError(
                f"Sample: 'length_scale' must hold one value per grain ({self.r.size}), got "
                f"shape {self.length_scale.shape}."
            )
        self.lo, self.hi = np.asarray(lo, float), np.asarray(hi, float)
        self.porosity = float(porosity)
        self.meta = dict(meta or {})
        self.bonds = np.zeros((0, 2), np.int64) if bonds is None else np.asarray(bonds, np.int64)

    @property
    def shape(self):
        """ "box" or "cylinder"."""
        return self.meta.get("shape", "box")

    @property
    def cylinder(self):
        """(centre (x, y), radius) in m of a cylinder sample."""
        return _cylinder_of(self.lo, self.hi)

    def remove_floating(self):
        """Drop the grains without a bond (after ``install_bonds``: every pair within g_b,
        so within any contact or far-field reach, is bonded; a grain without one touches
        nothing), renumber the bonds and re-measure the porosity; returns how many went."""
        keep = np.zeros(self.r.size, bool)
        keep[self.bonds.ravel()] = True
        gone = int(self.r.size - keep.sum())
        new = np.cumsum(keep) - 1
        self.x, self.r, self.bonds = self.x[keep], self.r[keep], new[self.bonds]
        self.length_scale = self.length_scale[keep]
        self.porosity = measured_porosity(self.x, self.r, self.lo, self.hi, self.shape)
        self.meta["floating_removed"] = self.meta.get("floating_removed", 0) + gone
        return gone

    def particles(self, density):
        """Particles of these grains (density kg/m^3), with their length scales."""
        return Particles(self.x, self.r, density=density, length_scales=self.length_scale)

    @property
    def graded(self):
        """Whether the grains carry length scales other than 1."""
        return bool(np.any(self.length_scale != 1.0))

    def install_bonds(self, g_b):
        """Bond every pair whose surface gap is at most ``g_b`` (m; in a graded sample, times
        the pair's scale); returns the count."""
        positive("Sample.install_bonds", "g_b", g_b, allow_zero=True)
        ls = self.length_scale
        row_start, nbr, _, _ = build_list(self.x, self.r, g_b * float(ls.max()) + 1e-300)
        i = np.repeat(np.arange(self.r.size), np.diff(row_start))
        gap = np.linalg.norm(self.x[nbr] - self.x[i], axis=1) - self.r[i] - self.r[nbr]
        keep = gap <= (g_b * pair_scale(ls, i, nbr) if self.graded else g_b)
        self.bonds = np.c_[i[keep], nbr[keep]].astype(np.int64)
        self.meta["g_b"] = float(g_b)
        return len(self.bonds)

    def save(self, path):
        """Write the sample to ``path`` (.npz), atomically: runs sharing a cache never read half a
        file."""
        write_atomically(
            path,
            lambda fh: np.savez(
                fh,
                x=self.x,
                r=self.r,
                lo=self.lo,
                hi=self.hi,
                bonds=self.bonds,
                porosity=self.porosity,
                meta=json.dumps(self.meta),
                length_scale=self.length_scale,
            ),
        )

    @classmethod
    def load(cls, path):
        """A sample written by ``save``."""
        with np.load(path) as f:
            return cls(
                f["x"],
                f["r"],
                f["lo"],
                f["hi"],
                float(f["porosity"]),
                json.loads(str(f["meta"])),
                f["bonds"],
                # (a sample cached before graded samples is uniform)
                f["length_scale"] if "length_scale" in f.files else None,
            )


def inside_faces(x, r, lo, hi, shape="box"):
    """Centres ``x`` (m, (n, 3)) moved just inside the faces of the box lo..hi (or of its
    inscribed upright cylinder) where a grain of radius ``r`` sticks out: the generation's soft
    walls leave a grain pressed into one up to its overlap outside, and a wall placed at the
    face, as the cells place theirs, would push it from the first step. Returns a new array."""
    x = np.array(x, float)
    axes = range(3) if shape == "box" else (2,)
    for a in axes:
        x[:, a] = np.clip(x[:, a], lo[a] + r, hi[a] - r)
    if shape == "cylinder":
        c, R = _cylinder_of(lo, hi)
        d = x[:, :2] - c
        rho = np.hypot(d[:, 0], d[:, 1])
        out = rho + r > R
        x[out, :2] = c + d[out] * ((R - r[out]) / rho[out])[:, None]
    return x


def radius_expansion(
    lo,
    hi,
    porosity,
    psd=MAASTRICHT_PSD,
    scale=1.0,
    mu=0.5,
    E_mod=1e8,
    density=2556.0,
    seed=0,
    tol=0.005,
    stages=10,
    steps_per_stage=400,
    settle_steps=4000,
    shape="box",
    grade=None,
):
    """Fill the box lo..hi (m), or with ``shape="cylinder"`` the upright cylinder inscribed
    in it (x and y sides equal: its diameter), with grains of ``psd`` (times ``scale``) to
    ``porosity`` by radius expansion (module doc). With ``grade`` (``femdem.dem.grading``) a
    grain placed at x is drawn times ``grade.factor(x)`` more and carries that factor as its
    length scale; grains are placed at a number density proportional to the factor^-3. Raises
    InputError with the porosity reached when that is more than ``tol`` from the target (a
    packing too dense for this PSD and friction keeps large overlaps). Returns a Sample."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    if lo.shape != (3,) or hi.shape != (3,) or np.any(hi <= lo):
        raise InputError("radius_expansion: 'lo' and 'hi' must be 3-vectors with hi > lo (m).")
    if not 0.2 < porosity < 0.95:
        raise InputError(f"radius_expansion: 'porosity' must lie in (0.2, 0.95), got {porosity}.")
    if shape not in ("box", "cylinder"):
        raise InputError(f"radius_expansion: 'shape' must be 'box' or 'cylinder', got {shape!r}.")
    if shape == "cylinder" and not np.isclose(hi[0] - lo[0], hi[1] - lo[1], rtol=1e-9):
        raise InputError(
            "radius_expansion: a cylinder needs equal x and y sides (its diameter); got "
            f"{hi[0] - lo[0]:.4g} and {hi[1] - lo[1]:.4g} m."
        )
    if grade is not None and not callable(getattr(grade, "factor", None)):
        raise InputError(
            "radius_expansion: 'grade' must be a femdem.dem.grading grade (RadialGrade, "
            f"PlanarGrade) or None, got {type(grade).__name__}."
        )
    if scale * float(np.max(psd[1])) >= (hi - lo).min():
        raise InputError("radius_expansion: the box is smaller than the largest grain; enlarge it.")
    rng = np.random.default_rng(seed)
    c, Rc = _cylinder_of(lo, hi)
    V = float(np.prod(hi - lo)) if shape == "box" else np.pi * Rc * Rc * float(hi[2] - lo[2])
    growth = dict(
        porosity=porosity,
        mu=mu,
        E_mod=E_mod,
        density=density,
        tol=tol,
        stages=stages,
        steps_per_stage=steps_per_stage,
        settle_steps=settle_steps,
        shape=shape,
    )
    meta = {"target_porosity": porosity, "scale": scale, "mu": mu, "E_mod": E_mod, "seed": seed}
    if grade is not None:
        x, r_full, ls = _graded_grains(lo, hi, porosity, psd, scale, grade, rng, shape, V)
        # damped as the settling is: at 0.05 the grains wander some four diameters while they
        # grow (harmless in a uniform fill), which carries fine grains into the coarse part
        return _expand(
            x,
            r_full,
            ls,
            lo,
            hi,
            {**meta, "grade": grade.describe()},
            **growth,
            growth_damping=GRADED_GROWTH_DAMPING,
        )
    pool = draw_diameters(20000, psd, scale, rng)
    n = max(2, int(round((1 - porosity) * V / np.mean(np.pi / 6 * pool**3))))
    r_full = 0.5 * draw_diameters(n, psd, scale, rng)
    fit = ((1 - porosity) * V / np.sum(4 / 3 * np.pi * r_full**3)) ** (1 / 3)
    if abs(fit - 1) > 0.1:
        raise InputError(
            f"radius_expansion: {n} grains are too few to hold the PSD at this porosity (sizes "
            "would "
            f"change by {fit - 1:+.0%}); enlarge the box."
        )
    r_full *= fit  # the exact solid volume
    x = lo + r_full[:, None] + rng.uniform(size=(n, 3)) * (hi - lo - 2 * r_full[:, None])
    if shape == "cylinder":
        # centres uniform over the disc the grain's full size fits in
        rho = (Rc - r_full) * np.sqrt(rng.uniform(size=n))
        phi = rng.uniform(0.0, 2.0 * np.pi, n)
        x[:, 0], x[:, 1] = c[0] + rho * np.cos(phi), c[1] + rho * np.sin(phi)
    return _expand(x, r_full, np.ones(n), lo, hi, meta, **growth)


# local damping while a graded fill grows (docs/softrock.md, "Graded samples")
GRADED_GROWTH_DAMPING = 0.7


def _graded_grains(lo, hi, porosity, psd, scale, grade, rng, shape, V):
    """Centres, full radii (m) and length scales of a graded fill: candidate centres uniform
    over the sample, each kept with probability g^-3 (g the grade's factor there) and given a
    diameter drawn from the PSD times scale g, until the grains' volume is the sample's solid
    volume; then centres moved inside the faces by their radii."""
    c, Rc = _cylinder_of(lo, hi)
    target = (1.0 - porosity) * V
    v_mean = float(np.mean(np.pi / 6.0 * draw_diameters(20000, psd, scale, rng) ** 3))
    xs, ds, gs, solid = [], [], [], 0.0
    while solid < target:
        m = max(1000, int(2.0 * (target - solid) / v_mean))
        cand = lo + rng.uniform(size=(m, 3)) * (hi - lo)
        if shape == "cylinder":
            rho = Rc * np.sqrt(rng.uniform(size=m))
            phi = rng.uniform(0.0, 2.0 * np.pi, m)
            cand[:, 0], cand[:, 1] = c[0] + rho * np.cos(phi), c[1] + rho * np.sin(phi)
        g = np.asarray(grade.factor(cand), float)
        keep = rng.uniform(size=m) < g**-3
        cand, g = cand[keep], g[keep]
        if not g.size:
            continue
        d = draw_diameters(g.size, psd, scale, rng) * g
        vol = solid + np.cumsum(np.pi / 6.0 * d**3)
        take = min(int(np.searchsorted(vol, target)) + 1, g.size)
        xs.append(cand[:take])
        ds.append(d[:take])
        gs.append(g[:take])
        solid = float(vol[take - 1])
    x, r_full, ls = np.concatenate(xs), 0.5 * np.concatenate(ds), np.concatenate(gs)
    if 2.0 * r_full.max() >= (hi - lo).min():
        raise InputError(
            "radius_expansion: the box is smaller than the largest graded grain; enlarge it or "
            "lower the grade's ratio."
        )
    r_full *= (target / np.sum(4.0 / 3.0 * np.pi * r_full**3)) ** (1.0 / 3.0)
    return inside_faces(x, r_full, lo, hi, shape), r_full, ls


def _expand(
    x,
    r_full,
    ls,
    lo,
    hi,
    meta,
    porosity,
    mu,
    E_mod,
    density,
    tol,
    stages,
    steps_per_stage,
    settle_steps,
    shape,
    growth_damping=0.05,
):
    """Grow the grains at ``x`` from 1/1.6 of their full radii ``r_full`` in ``stages``
    between frictionless walls, settle them, and measure the porosity (module doc); a Sample
    with ``meta`` and the grains' length scales ``ls``."""
    n = r_full.size
    c, Rc = _cylinder_of(lo, hi)
    free = {"mu": 0.0}
    if shape == "box":
        walls = [
            Plane(lo, [1, 0, 0], material=free),
            Plane(hi, [-1, 0, 0], material=free),
            Plane(lo, [0, 1, 0], material=free),
            Plane(hi, [0, -1, 0], material=free),
            Plane(lo, [0, 0, 1], material=free),
            Plane(hi, [0, 0, -1], material=free),
        ]
    else:
        walls = [Plane(lo, [0, 0, 1], material=free), Plane(hi, [0, 0, -1], material=free)]
        walls.append(
            Cylinder([c[0], c[1], lo[2]], [0, 0, 1], Rc, -Rc, hi[2] - lo[2] + Rc, material=free)
        )
    grains = Particles(x, r_full / 1.6, density=density)
    law = LinearLaw(E_mod=E_mod, kappa=1.5, mu=mu)
    sim = Simulation(
        grains,
        law,
        walls,
        local_damping=growth_damping,
        initial_wall_overlap=1.0,
        skin=0.2 * float(np.mean(r_full)),
        allow_unstable_dt=True,
    )
    for k in range(1, stages + 1):
        grains.r[:] = r_full[grains.ids] * (1 / 1.6 + (1 - 1 / 1.6) * k / stages)
        grains.m[:] = density * 4 / 3 * np.pi * grains.r**3
        sim.state_changed()
        sim.set_dt(None)
        sim.run(steps_per_stage)
    sim.alpha = 0.7  # settle as the authors consolidate
    sim.set_dt(None)
    sim.run(settle_steps)
    order = np.argsort(grains.ids)
    xs, rs = inside_faces(grains.x[order], grains.r[order], lo, hi, shape), grains.r[order].copy()
    reached = measured_porosity(xs, rs, lo, hi, shape)
    if abs(reached - porosity) > tol:
        raise InputError(
            f"radius_expansion: porosity {porosity} cannot be reached with this PSD and mu = {mu}: "
            f"the packing settled at {reached:.4f} (overlaps take the rest); aim looser or lower "
            "mu."
        )
    meta = {**meta, "grains": n, "shape": shape}
    return Sample(xs, rs, lo, hi, reached, meta, length_scale=ls)  # (ls is in id order)
