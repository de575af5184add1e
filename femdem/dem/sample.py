"""Bonded-rock samples: grain sizes from a size distribution, a box filled to a target
porosity by radius expansion, bonds installed by gap, and the sample saved and reloaded.

Choices (PHYSICS.md is silent): a PSD is read as percent passing by mass (the usual sieve
convention), so diameters are drawn from the mass distribution and thinned by (d_min/d)^3
to number frequencies. Radius expansion follows the authors' workflow: grains placed at
random at 1/1.6 of their size, grown to full size in 10 stages between frictionless walls
with local damping 0.05, then settled. The solid volume is set by the target porosity, so
the porosity reached is the target less the overlaps the packing keeps; it is measured
(sphere volumes minus pair lenses and wall caps) and reported.
"""

import json

import numpy as np

from ..errors import InputError, positive
from .laws import LinearLaw
from .neighbours import build_list
from .particles import Particles
from .simulation import Simulation
from .softrock.calibration import MAASTRICHT_PSD
from .walls import Plane



def draw_diameters(n, psd=MAASTRICHT_PSD, scale=1.0, rng=None):
    """``n`` diameters (m) whose mass distribution follows ``psd`` = (percent passing,
    diameters), every diameter times ``scale`` (the upscaling factor S)."""
    pct, d = (np.asarray(a, float) for a in psd)
    if pct.shape != d.shape or pct.size < 2 or np.any(np.diff(pct) <= 0) or np.any(np.diff(d) < 0) \
            or pct[0] != 0 or pct[-1] != 100 or d[0] <= 0:
        raise InputError("draw_diameters: 'psd' must be (percent passing 0..100 increasing, diameters > 0 "
                         "non-decreasing), e.g. femdem.dem.sample.MAASTRICHT_PSD.")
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


def measured_porosity(x, r, lo, hi):
    """1 - (solid volume in the box) / (box volume): sphere volumes minus pair lenses and
    the caps that stick out through the box faces."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    heights = [h for a in range(3) for h in (x[:, a] - lo[a], hi[a] - x[:, a])]
    return 1.0 - solid_volume(x, r, heights) / float(np.prod(hi - lo))


class Sample:
    """Grains (positions ``x``, radii ``r``, m) in the box ``lo``..``hi`` with the porosity
    measured, and the bonded pairs (``bonds``: (k, 2) indices) once installed."""

    def __init__(self, x, r, lo, hi, porosity, meta=None, bonds=None):
        self.x, self.r = np.asarray(x, float), np.asarray(r, float)
        self.lo, self.hi = np.asarray(lo, float), np.asarray(hi, float)
        self.porosity = float(porosity)
        self.meta = dict(meta or {})
        self.bonds = np.zeros((0, 2), np.int64) if bonds is None else np.asarray(bonds, np.int64)

    def particles(self, density):
        """Particles of these grains (density kg/m^3)."""
        return Particles(self.x, self.r, density=density)

    def install_bonds(self, g_b):
        """Bond every pair whose surface gap is at most ``g_b`` (m); returns the count."""
        positive("Sample.install_bonds", "g_b", g_b, allow_zero=True)
        row_start, nbr, _, _ = build_list(self.x, self.r, g_b + 1e-300)
        i = np.repeat(np.arange(self.r.size), np.diff(row_start))
        gap = np.linalg.norm(self.x[nbr] - self.x[i], axis=1) - self.r[i] - self.r[nbr]
        keep = gap <= g_b
        self.bonds = np.c_[i[keep], nbr[keep]].astype(np.int64)
        self.meta["g_b"] = float(g_b)
        return len(self.bonds)

    def save(self, path):
        """Write the sample to ``path`` (.npz)."""
        np.savez(path, x=self.x, r=self.r, lo=self.lo, hi=self.hi, bonds=self.bonds,
                 porosity=self.porosity, meta=json.dumps(self.meta))

    @classmethod
    def load(cls, path):
        """A sample written by ``save``."""
        with np.load(path) as f:
            return cls(f["x"], f["r"], f["lo"], f["hi"], float(f["porosity"]), json.loads(str(f["meta"])), f["bonds"])


def radius_expansion(lo, hi, porosity, psd=MAASTRICHT_PSD, scale=1.0, mu=0.5, E_mod=1e8, density=2556.0,
                     seed=0, tol=0.005, stages=10, steps_per_stage=400, settle_steps=4000):
    """Fill the box lo..hi (m) with grains of ``psd`` (times ``scale``) to ``porosity`` by
    radius expansion (module doc). Raises InputError with the porosity reached when that is
    more than ``tol`` from the target (a packing too dense for this PSD and friction keeps
    large overlaps). Returns a Sample."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    if lo.shape != (3,) or hi.shape != (3,) or np.any(hi <= lo):
        raise InputError("radius_expansion: 'lo' and 'hi' must be 3-vectors with hi > lo (m).")
    if not 0.2 < porosity < 0.95:
        raise InputError(f"radius_expansion: 'porosity' must lie in (0.2, 0.95), got {porosity}.")
    if scale * float(np.max(psd[1])) >= (hi - lo).min():
        raise InputError("radius_expansion: the box is smaller than the largest grain; enlarge it.")
    rng = np.random.default_rng(seed)
    V = float(np.prod(hi - lo))
    pool = draw_diameters(20000, psd, scale, rng)
    n = max(2, int(round((1 - porosity) * V / np.mean(np.pi / 6 * pool**3))))
    r_full = 0.5 * draw_diameters(n, psd, scale, rng)
    fit = ((1 - porosity) * V / np.sum(4 / 3 * np.pi * r_full**3)) ** (1 / 3)
    if abs(fit - 1) > 0.1:
        raise InputError(f"radius_expansion: {n} grains are too few to hold the PSD at this porosity (sizes would "
                         f"change by {fit - 1:+.0%}); enlarge the box.")
    r_full *= fit  # the exact solid volume
    x = lo + r_full[:, None] + rng.uniform(size=(n, 3)) * (hi - lo - 2 * r_full[:, None])
    grains = Particles(x, r_full / 1.6, density=density)
    walls = [Plane(lo, [1, 0, 0], material={"mu": 0.0}), Plane(hi, [-1, 0, 0], material={"mu": 0.0}),
             Plane(lo, [0, 1, 0], material={"mu": 0.0}), Plane(hi, [0, -1, 0], material={"mu": 0.0}),
             Plane(lo, [0, 0, 1], material={"mu": 0.0}), Plane(hi, [0, 0, -1], material={"mu": 0.0})]
    law = LinearLaw(E_mod=E_mod, kappa=1.5, mu=mu)
    sim = Simulation(grains, law, walls, local_damping=0.05, initial_wall_overlap=1.0,
                     skin=0.2 * float(np.mean(r_full)), allow_unstable_dt=True)
    for k in range(1, stages + 1):
        grains.r[:] = r_full[grains.ids] * (1 / 1.6 + (1 - 1 / 1.6) * k / stages)
        grains.m[:] = density * 4 / 3 * np.pi * grains.r**3
        sim.state_changed()
        sim.set_dt(None)
        sim.run(steps_per_stage)
    sim.alpha = 0.7   # settle as the authors consolidate
    sim.set_dt(None)
    sim.run(settle_steps)
    order = np.argsort(grains.ids)
    xs, rs = grains.x[order].copy(), grains.r[order].copy()
    reached = measured_porosity(xs, rs, lo, hi)
    if abs(reached - porosity) > tol:
        raise InputError(f"radius_expansion: porosity {porosity} cannot be reached with this PSD and mu = {mu}: "
                         f"the packing settled at {reached:.4f} (overlaps take the rest); aim looser or lower mu.")
    meta = {"target_porosity": porosity, "scale": scale, "mu": mu, "E_mod": E_mod, "seed": seed, "grains": n}
    return Sample(xs, rs, lo, hi, reached, meta)
