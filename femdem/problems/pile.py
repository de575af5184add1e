"""The cone-ended pile jacked into bonded soft rock (docs/theory.md, section 5): the rock near the
pile in the soft-rock DEM, the far field an elastic continuum (dolfinx FEM or the FDM grid)
coupled through an overlap shell, or the DEM alone filling the chamber (the reference).

Geometry: the pile axis is the z axis, the rock's free surface is at z = H (the chamber
height), the chamber base at z = 0. A sector of 90 or 180 degrees starts at theta = 0 (the
plane y = 0; a quarter's second plane is x = 0) and has frictionless symmetry planes; forces
are reported for the full pile (sector forces times 360 / angle). Units SI; pile forces are
compression positive (the rock pushing the pile up).

Choices where the issue and the paper are silent, and why:
- The DEM zone is carved from a box sample made by radius expansion (the authors' workflow,
  femdem.dem.sample): the box's planes x = 0 and y = 0 are the sector's symmetry planes, and
  grains wholly inside the zone's radius are kept (the cylinder's wall effect, as a
  generation inside a cylinder gives). The rock is then consolidated by servo walls (the
  cylinder and a temporary top platen) to p0, the platen is lifted off (free surface; no
  gravity, as the element tests) and the rock settles.
- Pile-grain contacts: linear, kn/ks = 1 (the authors' grain-structure template), mu = 0.2
  (the paper), E_mod = 2.5 GPa, the rock's bond modulus, rather than the template's 10 GPa:
  the wall contact kn = pi E_mod R is then twice a bond's normal stiffness, overlaps stay
  below 1 % of a grain at the forces seen (reported as max_pile_overlap), and the pile does
  not set the time step (10 GPa would cut it by about 2).
- The far field starts stress-free and takes the shell forces relative to the consolidated
  state (Coupling's subtract_initial): for a linear elastic far field that is the same as a
  continuum pre-stressed with p0 by superposition.
- The far field is explicit (mode "dynamic") on both back-ends, mass-proportionally damped at
  the rate that critically damps the chamber's lowest mode, so both back-ends run the same
  scheme and the DEM's steps set the pace; its E and nu are measured on the same rock by a
  small-strain triaxial test (``elastic_constants``), its density is rho_s (1 - n).
- The far field's outer boundary (r = R) is fixed in the continuum (radially fixed and held
  vertically: a roller on a curved face is not available on both back-ends); in the all-DEM
  reference the chamber wall and base are rigid and frictionless.
"""

import hashlib
import json
import math
import os
import pickle
import time
from dataclasses import asdict, dataclass, fields

import numpy as np
from mpi4py import MPI

from ..dem import BondDamageLaw, Cylinder, Plane, Servo, Simulation
from ..dem.particles import DRIVEN
from ..dem.sample import Sample, solid_volume
from ..dem.servo import Area, Length
from ..dem.softrock import SoftRock
from ..dem.walls import cone_pile
from ..errors import InputError
from ..io.arguments import fits_in_memory
from ..io.atomic import write_atomically
from ..io.cache import SAMPLES, samples_dir
from .element_tests import GRAIN_BYTES, TriaxialCell, grain_count, rock_sample

SECTORS = (90.0, 180.0, 360.0)


@dataclass
class PileScene:
    """The pile problem's parameters.

    Parameters
    ----------
    Every field below, each with its unit in its comment: lengths "in D" are multiples of the
    pile diameter, ``shell``, ``elastic_edge`` in mean grain diameters (d50 S), stresses in Pa,
    angles in degrees. ``RANGES`` holds each field's allowed range, checked when the scene is
    made; ``check()`` the relations between fields. docs/pile.md explains each choice."""

    diameter: float = 1e-3          # m, the pile D
    apex_angle: float = 60.0        # degrees, full cone angle
    sector: float = 90.0            # degrees: 90, 180 or 360
    scale: float = 2.0              # particle upscaling S
    dem_radius: float = 2.0         # D, the DEM zone's radius (shell included)
    dem_depth: float = 3.5          # D, the DEM zone's depth below the surface (shell included)
    sample_radius: float = 0.0      # D, radius of the box sample the zone is carved from (0: the zone's own)
    sample_depth: float = 0.0       # D, depth of that box sample (0: the zone's own)
    shell: float = 1.5              # d50 S, overlap shell thickness
    chamber_radius: float = 15.0    # D
    chamber_height: float = 15.0    # D
    p0: float = 1e5                 # Pa, in-situ (consolidation) stress
    depth: float = 1.0              # D, final depth of the cone shoulder below the surface
    velocity: float = 0.5           # m/s, jacking rate
    ramp: float = 0.05              # D of travel over which the pile speeds up from rest
    pile_E: float = 2.5e9           # Pa, pile-grain contact modulus
    pile_mu: float = 0.2
    local_damping: float = 0.7      # the DEM's (PFC local damping)
    porosity: float = 0.52
    seed: int = 0
    mesh_size: float = 1.0          # continuum element size at the shell, in shell thicknesses
    safety: float = 0.7             # DEM step as a fraction of the stable one (the pile contact adds ~15 %)
    step_bound: str = "gershgorin"  # the stable step: Gershgorin's bound, or the network's largest eigenvalue
                                    # ("eigen": 1.9x the step on the default rock, stable, but the smoke
                                    # pile's mean force came 10 % lower at it: docs/performance.md)
    n_sub: int = 0                  # DEM steps per continuum step (0: the largest the continuum allows)
    elastic_edge: float = 10.0      # d50 S, the cube of the small-strain tests that give the far field's E, nu
    elastic_axes: int = 3           # how many axes (z, x, y) those tests are run along and averaged
    far_E: float = 0.0              # Pa, the far field's E if given (0: measured on the rock, elastic_constants)
    far_nu: float = 0.0             # the far field's nu when far_E is given
    surcharge: float = 0.0          # Pa, dead load on the DEM zone's top surface (0: free surface)
    outer: str = "fixed"            # chamber's outer boundary: "fixed" or "stress" (radial stress kept at p0)

    # each field's allowed range, checked when the scene is made (lo, hi, whether lo is open);
    # the relations between fields are check()'s
    RANGES = {"diameter": (0, 1.0, True), "apex_angle": (0, 180.0, True), "sector": (0, 360.0, True), "scale": (0, 100.0, True),
              "dem_radius": (0, 1e3, True), "dem_depth": (0, 1e3, True), "sample_radius": (0, 1e3, False),
              "sample_depth": (0, 1e3, False), "shell": (0, 100.0, True), "chamber_radius": (0, 1e4, True),
              "chamber_height": (0, 1e4, True), "p0": (0, 1e9, True), "depth": (0, 1e3, True),
              "velocity": (0, 1e3, True), "ramp": (0, 1e3, False), "pile_E": (0, 1e13, True), "pile_mu": (0, 10.0, False),
              "local_damping": (0, 0.99, False), "porosity": (0, 1.0, True), "seed": (0, 2**63 - 1, False),
              "mesh_size": (0, 100.0, True), "safety": (0, 1.0, True), "n_sub": (0, 10**6, False),
              "elastic_edge": (4, 100.0, False), "elastic_axes": (1, 3, False), "far_E": (0, 1e13, False),
              "far_nu": (-1, 0.5, True), "surcharge": (0, 1e9, False)}

    def __post_init__(self):
        """Every field a number of its kind, finite and in its range (RANGES), or one of its
        words, before anything is built; InputError names the field and what it allows."""
        for f in fields(self):
            v = getattr(self, f.name)
            if f.type is str:
                if not isinstance(v, str):
                    raise InputError(f"pile: '{f.name}' must be a word, got {v!r}.")
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
                raise InputError(f"pile: '{f.name}' must be a number, got {v!r}.")
            if f.type is int and (not math.isfinite(v) or int(v) != v):
                raise InputError(f"pile: '{f.name}' must be a whole number, got {v!r}.")
            lo, hi, lo_open = self.RANGES[f.name]
            if not (math.isfinite(v) and (v > lo if lo_open else v >= lo) and v <= hi):
                raise InputError(f"pile: '{f.name}' must be a finite number in {'(' if lo_open else '['}{lo:g}, {hi:g}]"
                                 f", got {v!r}.")

    @property
    def rock(self):
        return SoftRock().upscaled(self.scale)

    @property
    def d50(self):
        """Mean grain diameter (PSD median times S), m."""
        pct, d = self.rock.sizes()
        return float(np.interp(50.0, pct, d))

    @property
    def fraction(self):
        return self.sector / 360.0

    def lengths(self):
        """(R_dem, H_dem, t, R_chamber, H_chamber) in m."""
        D = self.diameter
        return (self.dem_radius * D, self.dem_depth * D, self.shell * self.d50, self.chamber_radius * D,
                self.chamber_height * D)

    def cone_height(self):
        return 0.5 * self.diameter / math.tan(math.radians(0.5 * self.apex_angle))

    # what the run-time estimate stands on, measured on the default scene (docs/performance.md):
    # its DEM step at S = 1 (the step grows as S: masses as S^3, stiffnesses as S), and the
    # coupled pile's particle-steps per second on the project's 2-core machine
    DT_AT_S1 = 6.2e-9               # s
    PARTICLE_STEPS_PER_S = 2.0e6

    def estimate(self, all_dem=False):
        """What the run will cost before anything is built: {"grains": the DEM zone's (or with
        ``all_dem`` the chamber's) estimated grain count, "steps": DEM steps to the final depth,
        "hours": wall time at PARTICLE_STEPS_PER_S, "bytes": memory at GRAIN_BYTES a grain}."""
        R, H, _, Rc, Hc = self.lengths()
        r, h = (Rc, Hc) if all_dem else (R, H)
        grains = grain_count(self.rock, self.fraction * math.pi * r * r * h, self.porosity)
        travel = 0.02 * self.diameter + self.cone_height() + self.depth * self.diameter
        steps = travel / (self.velocity * self.DT_AT_S1 * self.scale)
        return {"grains": grains, "steps": steps, "hours": grains * steps / self.PARTICLE_STEPS_PER_S / 3600.0,
                "bytes": grains * GRAIN_BYTES}

    def inertial_number(self, p):
        """I = (v / D) d50 S / sqrt(p / rho_s) at the mean stress p (Pa)."""
        return self.velocity / self.diameter * self.d50 / math.sqrt(p / self.rock.density)

    def check(self, all_dem=False):
        """Refuse bad input before any long work (InputError names the parameter)."""
        if self.step_bound not in ("eigen", "gershgorin"):
            raise InputError(f"pile: 'step_bound' must be 'eigen' or 'gershgorin', got {self.step_bound!r}.")
        if self.sector not in SECTORS:
            raise InputError(f"pile: 'sector' must be 90, 180 or 360 degrees, got {self.sector:g}.")
        if not (self.velocity > 0 and self.depth > 0 and math.isfinite(self.velocity) and math.isfinite(self.depth)):
            raise InputError(f"pile: 'velocity' (--rate, m/s) and 'depth' (--depth, D) must be finite and > 0, got "
                             f"{self.velocity:g} and {self.depth:g}.")
        if not (self.p0 > 0 and math.isfinite(self.p0)):
            raise InputError(f"pile: 'p0' (--p0, the in-situ stress) must be a finite number of Pa > 0, got {self.p0:g}; "
                             "e.g. 1e5.")
        D, d = self.diameter, self.d50
        R, H, t, Rc, Hc = self.lengths()
        if R < 0.5 * D + 3 * d:
            raise InputError(f"pile: 'dem_radius' {self.dem_radius:g} D ({R * 1e3:.3g} mm) is under D/2 + 3 grains "
                             f"({(0.5 * D + 3 * d) * 1e3:.3g} mm at d50 S = {d * 1e6:.0f} um); widen it or lower S.")
        if t <= 0 or R - t < 0.5 * D + 2 * d:
            raise InputError(f"pile: the shell ({self.shell:g} grains) leaves no free rock round the pile; "
                             "thin the shell or widen 'dem_radius'.")
        tip_final = (self.depth * D + self.cone_height())
        if H - t < tip_final + 2 * d:
            raise InputError(f"pile: 'dem_depth' {self.dem_depth:g} D puts the shell within 2 grains of the final tip "
                             f"({tip_final / D:.2f} D deep); deepen it to at least {(tip_final + 2 * d + t) / D:.2f} D.")
        for name, zone in (("sample_radius", "dem_radius"), ("sample_depth", "dem_depth")):
            if getattr(self, name) and getattr(self, name) < getattr(self, zone):
                raise InputError(f"pile: '{name}' {getattr(self, name):g} D must be 0 (the zone's own) or at least "
                                 f"'{zone}' {getattr(self, zone):g} D: the zone is carved from that sample.")
        if not all_dem and (Rc <= R + t or Hc <= H + t):
            raise InputError(f"pile: the chamber ({self.chamber_radius:g} x {self.chamber_height:g} D) must be larger "
                             f"than the DEM zone plus a shell ({(R + t) / D:.2f} x {(H + t) / D:.2f} D).")
        I0 = self.inertial_number(self.p0)
        if I0 > 0.1:
            raise InputError(f"pile: the rate {self.velocity:g} m/s gives an inertial number {I0:.3g} at p0 "
                             f"(above 0.1: not quasi-static); lower 'velocity' below "
                             f"{0.1 * self.velocity / I0:.3g} m/s.")
        if not self.surcharge >= 0:
            raise InputError(f"pile: 'surcharge' must be >= 0 Pa (0: a free surface), got {self.surcharge:g}.")
        if self.elastic_axes not in (1, 2, 3) or self.elastic_edge < 4:
            raise InputError(f"pile: 'elastic_axes' must be 1, 2 or 3 and 'elastic_edge' at least 4 grains, got "
                             f"{self.elastic_axes} and {self.elastic_edge:g}.")
        if not (self.far_E == 0 or 1e6 <= self.far_E <= 1e12) or not -1.0 < self.far_nu < 0.5:
            raise InputError(f"pile: 'far_E' must be 0 (measured on the rock) or in [1e6, 1e12] Pa and 'far_nu' in "
                             f"(-1, 0.5), got {self.far_E:g} and {self.far_nu:g}.")
        cost = self.estimate(all_dem)
        fits, memory = fits_in_memory(cost["grains"], GRAIN_BYTES)
        if not fits:
            raise InputError(f"pile: the {'chamber' if all_dem else 'DEM zone'} would hold about {cost['grains']:.3g} "
                             f"grains, {cost['bytes'] / 2**30:.3g} GiB, over half of this machine's "
                             f"{memory / 2**30:.3g} GiB; give a larger 'scale', a narrower 'dem_radius' or "
                             f"'dem_depth', or a 'sector' of 90.")
        if self.outer not in ("fixed", "stress"):
            raise InputError(f"pile: 'outer' must be 'fixed' (radially fixed) or 'stress' (constant radial stress "
                             f"p0), got {self.outer!r}.")

    def key(self, *names):
        d = asdict(self)
        return hashlib.sha1(json.dumps({k: d[k] for k in names}, sort_keys=True).encode()).hexdigest()[:12]


# the smoke pile: the smallest scene that still jacks a pile into bonded rock (231 grains at
# S = 2.5, under a minute of jacking), the one the cases' --smoke and the tests run
SMOKE = dict(scale=2.5, dem_radius=1.6, dem_depth=2.5, chamber_radius=5.0, chamber_height=6.0, depth=0.15,
             velocity=1.5, elastic_edge=7.0, elastic_axes=1)
# the paper's scene (docs/pile.md): the experiment's grain scale S = 1 (D / d50 about 8.6), a
# quarter of a 3 D x 8 D DEM zone in a 15 D x 20 D chamber, the shoulder jacked to 5 D at
# 1 m/s (an inertial number about 1e-3 at S = 1); about 4.3e4 grains and 9.4e5 DEM steps
PAPER = dict(scale=1.0, sector=90.0, dem_radius=3.0, dem_depth=8.0, chamber_radius=15.0, chamber_height=20.0,
             depth=5.0, velocity=1.0)
# where the tip resistance counts as steady in a deep run (D below the surface)
STEADY_D = (3.0, 5.0)


# ---------------------------------------------------------------------- the rock
def carve(sample, radius, sector, lo, z0=-np.inf):
    """The grains of a box ``sample`` (shifted by ``lo``) wholly inside the vertical cylinder
    of ``radius`` about the z axis and above ``z0`` (m); bonds between kept grains. Returns
    (x, r, bonds)."""
    x = sample.x + lo
    rho = np.hypot(x[:, 0], x[:, 1])
    keep = (rho + sample.r <= radius) & (x[:, 2] - sample.r >= z0)
    new = np.full(sample.r.size, -1, np.int64)
    new[keep] = np.arange(int(keep.sum()))
    b = sample.bonds
    both = keep[b[:, 0]] & keep[b[:, 1]] if b.size else np.zeros(0, bool)
    return x[keep], sample.r[keep], new[b[both]]


def sector_porosity(x, r, radius, z0, z1, sector):
    """1 - solid / volume of the sector cylinder (radius, z0..z1): sphere volumes less pair
    lenses and the caps cut off by the symmetry planes, the base and the top."""
    planes = [x[:, 2] - z0, z1 - x[:, 2]]
    if sector == 90.0:
        planes += [x[:, 0], x[:, 1]]
    elif sector == 180.0:
        planes += [x[:, 1]]
    solid = solid_volume(x, r, planes)
    return 1.0 - solid / (sector / 360.0 * math.pi * radius**2 * (z1 - z0))


class Rock:
    """The bonded DEM zone in its container (cylinder, base, symmetry planes, and a top
    platen while consolidating), on rank 0. ``radius``, ``depth`` (m) of the zone whose top
    is at ``z_top``."""

    def __init__(self, scene, radius, depth, z_top, cache_dir=SAMPLES):
        cache_dir = samples_dir(cache_dir)
        self.scene = scene
        rock = scene.rock
        R, H = radius, depth
        s = scene.sector
        # a larger box sample nests zones of several radii on the same grains near the pile
        Rb = max(R, scene.sample_radius * scene.diameter)
        Hb = max(H, scene.sample_depth * scene.diameter)
        lo = np.array([0.0 if s == 90.0 else -Rb, 0.0 if s < 360.0 else -Rb, z_top - Hb])
        size = np.array([Rb - lo[0], Rb - lo[1], Hb])
        box = rock_sample(rock, size, porosity=scene.porosity, seed=scene.seed, cache_dir=cache_dir)
        x, r, bonds = carve(box, R, s, lo, z0=z_top - H if Hb > H else -np.inf)
        self.box_porosity = box.porosity
        zlo = np.array([0.0 if s == 90.0 else -R, 0.0 if s < 360.0 else -R, z_top - H])
        self.sample = Sample(x, r, zlo, np.array([R, R, z_top]), box.porosity, bonds=bonds)
        self.radius, self.depth, self.z0, self.z_top = R, H, z_top - H, z_top
        frictionless = {"mu": 0.0}
        self.cylinder = Cylinder([0, 0, self.z0], [0, 0, 1], R, -R, 2 * H, material=frictionless, name="chamber")
        self.base = Plane([0, 0, self.z0], [0, 0, 1], material=frictionless, name="base")
        self.top = Plane([0, 0, z_top], [0, 0, -1], material=frictionless, name="platen")
        self.symmetry = []
        if s == 90.0:
            self.symmetry.append(Plane([0, 0, 0], [1, 0, 0], material=frictionless, name="sym_x0"))
        if s < 360.0:
            self.symmetry.append(Plane([0, 0, 0], [0, 1, 0], material=frictionless, name="sym_y0"))
        self.law = BondDamageLaw(rock)
        walls = [self.cylinder, self.base, self.top, *self.symmetry]
        self.sim = Simulation(self.sample.particles(rock.density), self.law, walls,
                              local_damping=scene.local_damping, safety=scene.safety, initial_wall_overlap=1.0,
                              step_bound=scene.step_bound)
        self.bonds0 = self.sim.install_bonds(bonds)
        self.sim.set_dt(None)

    def area_top(self):
        return self.scene.fraction * math.pi * self.cylinder.radius**2

    def consolidate(self, tol=0.02, check=200, max_steps=100_000, settle=2000):
        """Servo the chamber wall and the platen to p0 until both are within ``tol``; then lift
        the platen off (free surface; with a surcharge q, a dead load on the top surface,
        ``load_surface``) and let the rock settle ``settle`` steps. Returns steps."""
        sim, p0 = self.sim, self.scene.p0
        vmax = 2e-5 * self.scene.rock.d00 / sim.dt
        sim.servos = [Servo(self.cylinder, p0, relax=0.05, vmax=vmax),
                      Servo(self.top, p0, area=Area(self.scene.fraction * math.pi, Length.radius(self.cylinder),
                                                    Length.radius(self.cylinder)), relax=0.05, vmax=vmax)]
        steps = 0
        while True:
            sim.run(check)
            steps += check
            err = [abs(s.stress() / p0 - 1.0) for s in sim.servos]
            if max(err) < tol:
                break
            if steps >= max_steps:
                raise InputError(f"pile: the rock did not consolidate to p0 = {p0:g} Pa in {max_steps} steps "
                                 f"(stresses {[s.stress() for s in sim.servos]} Pa).")
        sim.servos = []
        self.cylinder.radial_velocity = 0.0
        self.top.velocity[:] = 0.0
        self.lateral_stress = Servo(self.cylinder, p0).stress()
        # the rock's plan as consolidated (the wall stays put from here): the surcharge's squares
        # must cover it, not the nominal radius, whose rim squares looked down the wall's gap
        self.radius = self.cylinder.radius
        if self.scene.surcharge > 0:
            self.load_surface(self.scene.surcharge)
        sim.remove_wall(self.top)
        sim.run(settle)
        x, r = sim.p.x, sim.p.r
        self.porosity = sector_porosity(x, r, self.radius, self.z0, float(np.max(x[:, 2] + r)), self.scene.sector)
        return steps + settle

    def load_surface(self, q):
        """Dead load of q (Pa) on the rock's top, as a flexible membrane would give it: the
        sector's plan is cut into squares of d50 S / 4, and each square's share of q times the
        top area goes, as a constant downward external force, to the highest grain within half
        a d50 S of it in plan (a membrane does not reach down through pores). Returns the
        number of grains loaded."""
        p = self.sim.p
        h = 0.25 * self.scene.d50
        R = self.radius
        g = np.arange(-R + 0.5 * h, R, h)
        X, Y = (a.ravel() for a in np.meshgrid(g, g, indexing="ij"))
        inside = np.hypot(X, Y) < R
        if self.scene.sector == 90.0:
            inside &= (X > 0) & (Y > 0)
        elif self.scene.sector == 180.0:
            inside &= Y > 0
        X, Y = X[inside], Y[inside]
        top = np.full(X.size, -np.inf)
        who = np.full(X.size, -1)
        reach = 0.5 * self.scene.d50   # a membrane bridges pores narrower than a grain
        for i in np.flatnonzero(p.x[:, 2] > self.z_top - 0.5 * self.depth):   # the upper half can be seen
            d2 = (X - p.x[i, 0]) ** 2 + (Y - p.x[i, 1]) ** 2
            z = p.x[i, 2] + np.sqrt(np.maximum(p.r[i] ** 2 - d2, 0.0))
            hit = (d2 < (p.r[i] + reach) ** 2) & (z > top)
            top[hit], who[hit] = z[hit], i
        seen = who[who >= 0]   # squares at the walls, where grains sit a radius off, see none
        p.f_ext[:, 2] -= q * self.area_top() * np.bincount(seen, minlength=p.n) / seen.size
        self.surcharge_grains = int(np.unique(seen).size)
        return self.surcharge_grains

    def surface(self, within):
        """Height of the rock's top (m): the highest grain top within ``within`` of the axis."""
        x, r = self.sim.p.x, self.sim.p.r
        near = np.hypot(x[:, 0], x[:, 1]) < within
        return float(np.max((x[:, 2] + r)[near]))


# the cached constants' method: 2 holds the cube at p0 until at rest before the test; 1 tested
# it as soon as its stresses were within 1 % of p0, while it still crept (docs/pile.md)
ELASTIC_METHOD = 2


def settle_at_rest(cell, p0, tol, chunk=500, max_chunks=60):
    """Hold every wall of a consolidated TriaxialCell under servo at ``p0`` (Pa) until no axis
    strains by more than ``tol`` over ``chunk`` steps; returns the steps taken. A sample whose
    stresses have just reached p0 within 1 % still creeps, by as much as a small-strain test's
    lateral strain (docs/pile.md)."""
    cell.servo(range(3), p0, vmax=cell.consolidation_speed())
    cell.set_reference()
    last = cell.strains()
    for k in range(max_chunks):
        cell.sim.run(chunk)
        e = cell.strains()
        if np.max(np.abs(e - last)) < tol:
            return (k + 1) * chunk
        last = e
    raise RuntimeError(f"pile: the small-strain cube did not come to rest at {p0:.4g} Pa within {max_chunks * chunk} "
                       f"steps (it still strains by {np.max(np.abs(e - last)):.2e} per {chunk} steps); raise S or "
                       "'elastic_edge'.")


def small_strain_test(cell, axis, p0, strain, steps=4000):
    """Young's modulus (Pa) and Poisson's ratio of a TriaxialCell at rest at ``p0`` from an axial
    strain ``strain`` (negative: extension) along ``axis`` in ``steps`` steps, the other walls
    under servo at p0, then a quarter as many steps for the servo to settle."""
    edge = float(np.mean(cell.lengths()))
    cell.set_reference()
    s0 = cell.stresses()
    rate = strain / (steps * cell.sim.dt)
    lateral = tuple(a for a in range(3) if a != axis)
    cell.servo(lateral, p0, vmax=10.0 * abs(rate) * edge)
    cell.move((axis,), rate)
    cell.sim.run(steps)
    cell.move((axis,), 0.0)
    cell.sim.run(steps // 4)   # let the lateral servo settle at the final strain
    e, s = cell.strains(), cell.stresses()
    return float((s[axis] - s0[axis]) / e[axis]), float(-0.5 * (e[lateral[0]] + e[lateral[1]]) / e[axis])


def mean_over_depth(z, F, lo, hi):
    """The mean of a history column ``F`` over shoulder depths lo..hi (D; ``z`` the rows'
    depths), from the history interpolated on a uniform depth grid."""
    return float(np.mean(np.interp(np.linspace(lo, hi, 201), z, F)))


def elastic_constants(scene, cache_dir=SAMPLES):
    """Young's modulus (Pa) and Poisson's ratio of the bonded rock, measured by small-strain
    triaxial tests on a cube of it (edge ``scene.elastic_edge`` d50 S) consolidated to p0 and held
    there until at rest (``settle_at_rest``):
    axial strain 2e-4 with the lateral walls under servo at p0, along each of the first
    ``scene.elastic_axes`` of z, x, y, averaged (one axis of a 450-grain cube scatters by a
    factor 2 between samples; the mean of three on 1300 grains by a few per cent). Cached as
    JSON beside the samples."""
    cache_dir = samples_dir(cache_dir)
    rock = scene.rock
    edge = scene.elastic_edge * scene.d50
    key = scene.key("scale", "porosity", "seed", "p0", "elastic_edge", "elastic_axes")
    path = os.path.join(cache_dir, f"elastic{ELASTIC_METHOD}_{key}.json") if cache_dir else None
    if path and os.path.exists(path):
        with open(path) as fh:
            return json.load(fh)
    Es, nus, broken, rest = [], [], 0, []
    strain = 2e-4
    for axis in (2, 0, 1)[:scene.elastic_axes]:
        sample = rock_sample(rock, [edge] * 3, porosity=scene.porosity, seed=scene.seed, cache_dir=cache_dir)
        cell = TriaxialCell(sample, rock, local_damping=0.7)
        cell.consolidate(scene.p0)
        rest.append(settle_at_rest(cell, scene.p0, tol=2.5e-4 * strain))
        E, nu = small_strain_test(cell, axis, scene.p0, strain)
        Es.append(E)
        nus.append(nu)
        broken += int(cell.broken())
    E, nu = float(np.mean(Es)), float(np.mean(nus))
    out = {"E": E, "nu": nu, "E_per_axis": Es, "nu_per_axis": nus, "grains": int(sample.r.size), "edge_m": edge,
           "axial_strain": strain, "broken_bonds": broken, "steps_to_rest": rest, "method": ELASTIC_METHOD}
    if not (E > 0 and -0.5 < nu < 0.5):
        raise RuntimeError(f"pile: the small-strain tests gave E = {E:.4g} Pa, nu = {nu:.3f}; the sample is too small "
                           "or not at rest (raise S or 'elastic_edge').")
    if path:
        write_atomically(path, lambda fh: json.dump(out, fh, indent=1), binary=False)
    return out


def far_field_constants(scene, cache_dir=SAMPLES):
    """The far field's E (Pa) and nu: ``scene.far_E``, ``far_nu`` when given, else measured
    on the rock (``elastic_constants``)."""
    if scene.far_E > 0:
        return {"E": scene.far_E, "nu": scene.far_nu, "given": True}
    return elastic_constants(scene, cache_dir)


def rock_strength(scene, strain=0.04, rate=200.0, cache_dir=SAMPLES):
    """Peak strength of the bonded rock in triaxial compression at confinements p0, 5 p0 and
    20 p0 (a prism 7 x 7 x 14 d50 S, frictionless platens, lateral servo, axial strain rate
    ``rate`` 1/s to ``strain``), and the Mohr-Coulomb envelope through the peaks: c (Pa), phi
    (degrees). Cached as JSON beside the samples."""
    cache_dir = samples_dir(cache_dir)
    from .cavity import mohr_coulomb_fit
    from .element_tests import triaxial
    rock, e = scene.rock, 7.0 * scene.d50
    confinements = [scene.p0, 5.0 * scene.p0, 20.0 * scene.p0]
    key = scene.key("scale", "porosity", "seed", "p0") + f"_{strain:g}_{rate:g}"
    path = os.path.join(cache_dir, f"strength_{key}.json") if cache_dir else None
    if path and os.path.exists(path):
        with open(path) as fh:
            return json.load(fh)
    peaks, grains = [], 0
    for s3 in confinements:
        sample = rock_sample(rock, [e, e, 2 * e], porosity=scene.porosity, seed=scene.seed, cache_dir=cache_dir)
        grains = int(sample.r.size)
        res = triaxial(TriaxialCell(sample, rock, local_damping=0.7), s3, strain, rate)
        k = int(np.argmax(res["q"]))
        peaks.append((float(res["q"][k]), float(res["eps_a"][k])))
    q = np.array([p[0] for p in peaks])
    c, phi = mohr_coulomb_fit(confinements, np.array(confinements) + q)
    out = {"confinements_Pa": confinements, "q_peak_Pa": q.tolist(), "eps_a_peak": [p[1] for p in peaks],
           "c_Pa": c, "phi_deg": math.degrees(phi), "grains": grains, "strain": strain, "rate_per_s": rate}
    if path:
        write_atomically(path, lambda fh: json.dump(out, fh, indent=1), binary=False)
    return out


# ---------------------------------------------------------------------- the far field
def chamber_bcs(sector, base, outer="fixed"):
    """Boundary conditions of the chamber: the ``base`` face fixed, the outer face fixed
    (``outer`` "fixed") or free ("stress": the far field is the increment on the pre-stress
    p0, so a free face keeps the radial stress at p0), the symmetry planes on rollers."""
    bcs = [("fixed", base)] + ([("fixed", "outer")] if outer == "fixed" else [])
    if sector == 90.0:
        bcs += [("roller", "ysym", 1), ("roller", "sym2", 0)]
    elif sector == 180.0:
        bcs += [("roller", "ysym", 1), ("roller", "sym2", 1)]
    return bcs


def far_field(scene, backend, E, nu, comm):
    """The elastic far field round the DEM zone: dolfinx on the sector pile_chamber mesh, or
    the FDM sector grid with matching planes at the core and shell radii and depths.
    Returns the continuum (mode "dynamic", damped) and the Overlap."""
    from ..continuum.fdm import FDMContinuum
    from ..continuum.fdm_grid import graded, sector_grid
    from ..coupling import Overlap, cylinder_core
    R, H, t, Rc, Hc = scene.lengths()
    rc, zb = R - t, Hc - H + t              # the core: r < rc, z > zb
    rho = scene.rock.density * (1.0 - scene.porosity)
    damping = math.pi * math.sqrt(E / rho) / Hc
    h = scene.mesh_size * t
    overlap = Overlap(cylinder_core(rc, zb), thickness=t)
    if backend == "fem":
        from meshes import load, pile_chamber

        from ..continuum.fem import FEMContinuum
        path = pile_chamber.build(R=Rc, H=Hc, r_dem=rc, d_dem=Hc - zb, t=t, size=h, growth=0.25,
                                  comm=comm, angle=scene.sector)
        md = load(path, comm)
        check_mesh_tags(md, overlap, comm)
        bcs = chamber_bcs(scene.sector, "base", scene.outer)
        cont = FEMContinuum(md, E, nu, rho=rho, bcs=bcs, mode="dynamic", damping=damping)
    elif backend == "fdm":
        n_core = max(2, int(math.ceil(rc / h)))
        rs = np.concatenate([np.linspace(0.05 * rc, rc, n_core + 1), [R],
                             graded(R, Rc, max(4, int(math.ceil(math.log(Rc / R) / math.log(1.3)))), 1.3)[1:]])
        nzc = max(2, int(math.ceil((Hc - zb) / h)))
        below = graded(0.0, zb - t, max(3, int(math.ceil(math.log(Hc / H) / math.log(1.3)))), 1.0 / 1.3)
        zs = np.concatenate([below, [zb], np.linspace(zb, Hc, nzc + 1)[1:]])
        nt = max(2, 2 * int(math.ceil(scene.sector / 360.0 * 2 * math.pi * R / h / 2)))
        grid = sector_grid(rs, zs, scene.sector, nt)
        bcs = chamber_bcs(scene.sector, "bottom", scene.outer)
        cont = FDMContinuum(grid, E, nu, rho=rho, bcs=bcs, mode="dynamic", damping=damping, comm=comm)
    else:
        raise InputError(f"pile: 'continuum' must be 'fem' or 'fdm', got {backend!r}.")
    return cont, overlap


def check_mesh_tags(md, overlap, comm):
    """Refuse a chamber mesh whose "dem" and "overlap" volumes are not the DEM core and shell."""
    from dolfinx import mesh as dmesh
    groups = {k: v.tag for k, v in md.physical_groups.items()}
    for name in ("dem", "overlap", "far"):
        if name not in groups:
            raise InputError(f"pile: the chamber mesh has no volume group '{name}' (it has {sorted(groups)}); "
                             "build it with meshes/pile_chamber.py.")
    msh, tags = md.mesh, md.cell_tags
    bad = 0
    for name, lo, hi in (("dem", -np.inf, 0.0), ("overlap", 0.0, overlap.thickness),
                           ("far", overlap.thickness, np.inf)):
        cells = tags.find(groups[name])
        mid = dmesh.compute_midpoints(msh, 3, cells)
        d = overlap.depth(mid)
        tol = 1e-9 * overlap.thickness
        bad += int(np.sum((d < lo - tol) | (d > hi + tol)))
    bad = comm.allreduce(bad)
    if bad:
        raise InputError(f"pile: {bad} cells of the chamber mesh lie outside the region their tag names (dem, "
                         "overlap, far) for this DEM zone; rebuild the mesh with this scene's r_dem, d_dem and t.")


# ---------------------------------------------------------------------- the run
class PileRun:
    """One pile test: ``backend`` "fem" or "fdm" (coupled, ``handshake`` "layer" or
    "bridging"), or None for the DEM filling the whole chamber (the reference; the chamber
    is then the scene's chamber_radius x chamber_height, which a coupled run compared with it
    shares). Collective over ``comm``; the DEM lives on rank 0.

    ``resume``: a ``state()`` saved by an earlier run of the same scene, back-end and
    handshake (on rank 0; None elsewhere; with the DEM spread, every rank its own, which holds
    its part under "part"): the consolidated rock is taken from it instead of being built
    again, the far field, coupling and pile are set up as that run set them up, and the run's
    DEM, continuum, coupling and history continue from where it was saved (bit for bit on the
    same number of ranks and threads).
    """

    def __init__(self, scene, backend="fem", handshake="layer", comm=None, cache_dir=SAMPLES,
                 log=print, resume=None, spread_dem=False):
        if comm is None:
            raise InputError("PileRun: pass comm= (the ranks that run the pile together, e.g. MPI.COMM_WORLD).")
        self.scene, self.backend, self.handshake = scene, backend, handshake
        self.comm = comm
        self.rank0 = self.comm.rank == 0
        # the DEM consolidated on rank 0, then spread over the ranks for the jacking
        self.spread = bool(spread_dem) and comm.size > 1
        self.log = log if self.rank0 else (lambda *a, **k: None)
        scene.check(all_dem=backend is None)
        resuming = self.comm.bcast(resume is not None, root=0)
        other = self.rank0 and resume is not None and \
            (resume.get("scene"), resume.get("backend"), resume.get("handshake")) != (asdict(scene), backend, handshake)
        if self.comm.bcast(other, root=0):   # (refused on every rank)
            raise InputError("pile: the checkpoint is of another run (scene, back-end or handshake differ); "
                             "resume with the options the run was started with, or start afresh.")
        was = self.comm.bcast(resume.get("spread", 0) if self.rank0 and resume is not None else 0, root=0)
        if resuming and was != (comm.size if self.spread else 0):
            raise InputError(f"pile: the checkpoint was saved by a run with its DEM "
                             f"{f'spread over {was} ranks' if was else 'on rank 0'}, this one has it "
                             f"{f'spread over {comm.size} ranks' if self.spread else 'on rank 0'}; resume "
                             f"{f'with mpirun -n {was} --spread-dem' if was else 'without --spread-dem'}.")
        if resuming and self.spread:
            has = isinstance(resume, dict) and isinstance(resume.get("part"), dict)
            if not all(self.comm.allgather(has)):
                raise InputError("pile: resuming a spread run needs every rank's own part of the checkpoint under "
                                 "'part' (femdem.io.checkpoint.load_part, or this rank's state()).")
        self.t_start = time.perf_counter()
        R, H, t, Rc, Hc = scene.lengths()
        self.cache_dir = cache_dir = samples_dir(cache_dir)
        self.elastic = None
        if backend is not None and scene.far_E > 0:
            self.elastic = far_field_constants(scene, cache_dir)
            self.log(f"pile: far field E = {scene.far_E / 1e6:.1f} MPa, nu = {scene.far_nu:.3f} (given)")
        elif backend is not None:
            self.elastic = self.comm.bcast(far_field_constants(scene, cache_dir) if self.rank0 else None, root=0)
            self.log(f"pile: rock E = {self.elastic['E'] / 1e6:.1f} MPa, nu = {self.elastic['nu']:.3f} "
                     f"(small-strain tests along {scene.elastic_axes} axes of a {self.elastic['grains']}-grain cube: "
                     f"E {', '.join(f'{x / 1e6:.0f}' for x in self.elastic['E_per_axis'])} MPa)")
        self.rock = None
        self._rock0 = None
        self._z_top = Hc   # the rock's initial top (Rock's z_top)
        info = None
        if self.rank0 and resume is not None:
            self._rock0 = resume["rock0"]
            self.rock = pickle.loads(self._rock0)
            info = resume["info"]
        elif self.rank0:
            zone = (R, H) if backend is not None else (Rc, Hc)
            self.rock = Rock(scene, zone[0], zone[1], z_top=Hc, cache_dir=cache_dir)
            steps = self.rock.consolidate()
            # the consolidated rock as the coupling and the pile find it, for a restart
            self._rock0 = pickle.dumps(self.rock, protocol=5)
            info = {"grains": int(self.rock.sim.p.n), "bonds": int(self.rock.bonds0), "consolidation_steps": steps,
                    "porosity_box": float(self.rock.box_porosity), "porosity_zone": float(self.rock.porosity),
                    "lateral_stress_Pa": float(self.rock.lateral_stress)}
        self.info = self.comm.bcast(info, root=0)
        self.log(f"pile: DEM zone {self.info['grains']} grains, {self.info['bonds']} bonds, porosity "
                 f"{self.info['porosity_zone']:.3f} (box sample {self.info['porosity_box']:.3f}), consolidated to "
                 f"p0 in {self.info['consolidation_steps']} steps")
        self.sim = self.rock.sim if self.rank0 else None
        if self.rank0:
            # a step outgrown mid-jacking is flagged, and the loop stops at the end of the
            # coupled step with a checkpoint (run()); a resumed run re-derives the steps
            self.sim.on_outgrown = "flag"
        self.cp = self.cont = self.overlap = None
        if backend is not None:
            E, nu = self.elastic["E"], self.elastic["nu"]
            self.cont, self.overlap = far_field(scene, backend, E, nu, self.comm)
            if self.rank0:
                self.sim.remove_wall(self.rock.cylinder)
                self.sim.remove_wall(self.rock.base)
            if self.spread:
                self._spread_dem()
            from ..coupling import Coupling
            # pad: a surface grain of the shell may stand up to a grain above the mesh's top
            self.cp = Coupling(self.sim, self.cont, self.overlap, handshake=handshake, comm=self.comm, pad=scene.d50,
                               fit_dt=handshake == "bridging",
                               n_sub=1 if handshake == "bridging" else (scene.n_sub or None))
        else:
            if self.rank0 and scene.outer == "stress":   # the all-DEM chamber wall held at p0
                self.sim.servos = [Servo(self.rock.cylinder, scene.p0, relax=0.05,
                                         vmax=2e-5 * scene.rock.d00 / self.sim.dt)]
            if self.spread:
                self._spread_dem()
        self.surface0 = None
        self.pile = None
        if self.rank0 or self.spread:
            self.surface0, lo = self._placement if self.spread else self._place()
            self.pile = self._pile()
            self.pile.point[2] -= lo
            self.sim.add_wall(self.pile)   # (collective when spread: every rank its own copy of the pile)
            self.tip0 = float(self.pile.point[2])
            self.t_jack0 = self.sim.time   # the ramp counts from here (the rock's consolidation took time too)
        self.t_setup = time.perf_counter() - self.t_start
        self.rows = []
        self.warned_shell = False
        self._overlap_max = 0.0
        self._k = 0               # continuum steps (DEM steps all-DEM) done by run()
        self.finished = False     # run() reached the final depth (or max_steps)
        self.wall_before = 0.0    # wall time of the runs this one resumed, s
        self.refits = 0           # times the steps were chosen again after an outgrown step
        if resuming:
            self._restore(resume)

    def _pile(self):
        """The pile wall with its tip 0.02 D above the surface."""
        sc = self.scene
        D, H = sc.diameter, sc.lengths()[1]
        mat = {"E_mod": sc.pile_E, "kappa": 1.0, "mu": sc.pile_mu}
        return cone_pile(D, self.surface0 + 0.02 * D, sc.apex_angle, length=4 * D + H, material=mat)

    def _place(self):
        """(The surface, the pile's drop): lowered until a grain is 0.01 D from its surface (no
        travel through air); the clearance shrinks as the pile goes down, so bisect on the
        drop (rank 0, on the whole rock)."""
        D, d = self.scene.diameter, self.scene.d50
        self.surface0 = self.rock.surface(0.5 * D + 2 * d)
        pile = self._pile()
        p = self.sim.p
        x = p.x.copy()

        def clear(drop):
            x[:, 2] = p.x[:, 2] + drop   # the grains raised = the pile lowered
            return float(np.min(pile.signed_distance(x) - p.r))

        lo, hi = 0.0, self.surface0 + 0.02 * D - float(np.min(p.x[:, 2]))
        for _ in range(50):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if clear(mid) > 0.01 * D else (lo, mid)
        return self.surface0, lo

    def _spread_dem(self):
        """The consolidated rock (rank 0's Simulation) spread over the ranks; the pile placed
        on the whole rock first (collective)."""
        from ..dem.distributed import DistributedSimulation
        self._placement = self.comm.bcast(self._place() if self.rank0 else None, root=0)
        self.sim = DistributedSimulation.spread(self.comm, self.sim if self.rank0 else None)
        self.sim.on_outgrown = "flag"

    def _owned(self):
        """This rank's grains (rows) of the DEM."""
        return self.sim.domain.owned_rows()

    def _max(self, v):
        return self.comm.allreduce(v, op=MPI.MAX) if self.spread else v

    def _sum(self, v):
        return self.comm.allreduce(v) if self.spread else v

    # ------------------------------------------------------------------ restart
    def state(self):
        """The whole run as a picklable dict (collective; rank 0's is complete, the others
        None): the scene, the consolidated rock as the run started from it, the rock now (its
        Simulation with walls, pile, bonds, contact history and ledger), the coupling's and
        the continuum's state, the history rows and the loop's position. With the DEM spread,
        every rank's dict holds its own part under "part" (its DistributedSimulation and its
        shell's coupling state) and rank 0's the rest ("rock" is then None)."""
        cp = self.cp.state() if self.cp is not None else None
        part = {"dem": self.sim, "coupling": cp} if self.spread else None
        if not self.rank0:
            return {"part": part} if self.spread else None
        st = {"scene": asdict(self.scene), "backend": self.backend, "handshake": self.handshake,
              "rock0": self._rock0, "info": self.info, "rock": None if self.spread else self.rock,
              "coupling": None if self.spread else cp, "spread": self.comm.size if self.spread else 0,
              "rows": [dict(r) for r in self.rows], "k": self._k, "finished": self.finished,
              "warned_shell": self.warned_shell,
              "overlap_max": self._overlap_max, "wall_s": self.wall_before + time.perf_counter() - self.t_start}
        if self.spread:
            st["part"] = part
        return st

    def save(self, checkpoint, steps, case_state=None):
        """Write ``state()`` with ``case_state()`` (rank 0) under "case" to ``checkpoint`` (a
        femdem.io.checkpoint.Checkpoints; collective): one file, or with the DEM spread a set
        of per-rank parts and rank 0's main file."""
        st = self.state()
        if self.rank0:
            st["case"] = case_state() if case_state else None
        if self.spread:
            part = st.pop("part")
            checkpoint.write_parts(self.comm, st if self.rank0 else None, part, steps)
        else:
            checkpoint.write(st, steps)

    def _restore(self, st):
        if self.spread:   # each rank its part of the DEM; the rows on every rank (records are collective)
            self.sim = st["part"]["dem"].attach(self.comm)
            self.sim.on_outgrown = "flag"
            loop = self.comm.bcast({k: st[k] for k in ("rows", "warned_shell", "overlap_max", "k", "wall_s",
                                                        "finished")} if self.rank0 else None, root=0)
        elif self.rank0:
            self.rock = st["rock"]
            self.sim = self.rock.sim
        if self.rank0 or self.spread:
            piles = [w for w in self.sim.walls if w.name == self.pile.name]
            if len(piles) != 1:
                raise InputError("pile: the checkpoint's DEM has no pile wall; start afresh.")
            self.pile = piles[0]
            loop = st if not self.spread else loop
            self.rows = [dict(r) for r in loop["rows"]]
            self.warned_shell, self._overlap_max = loop["warned_shell"], loop["overlap_max"]
            self._k, self.wall_before, self.finished = loop["k"], loop["wall_s"], loop["finished"]
        self._k, self.finished = self.comm.bcast((self._k, self.finished), root=0)
        if self.cp is not None:
            mine = st["part"]["coupling"] if self.spread else st["coupling"] if self.rank0 else None
            self.cp.set_state(mine, sim=self.sim)
        outgrown = self.comm.bcast(self.sim.outgrown if self.rank0 else None, root=0)
        if outgrown:   # stopped because the fixed step no longer held: choose the steps again
            old = self.comm.bcast(self.sim.dt if self.rank0 else None, root=0)
            if self.cp is not None:
                dt, n = self.cp.refit_steps()
            else:
                if self.rank0 or self.spread:
                    self.sim.set_dt(None)
                dt, n = self.comm.bcast(self.sim.dt if self.rank0 else None, root=0), 1
            self.refits += 1
            self.log(f"pile: resuming with the step re-derived for the stiffer network: DEM dt {old:.4g} -> "
                     f"{dt:.4g} s, {n} DEM step(s) per continuum step")

    # ------------------------------------------------------------------ measures (rank 0)
    def shoulder_depth(self):
        """Depth of the cone shoulder below the initial surface, m (negative above it)."""
        return self.surface0 - (float(self.pile.point[2]) + self.scene.cone_height())

    def shell_displacement(self):
        """Largest displacement of a shell grain since the coupling started, in d50 S."""
        if self.cp is None:
            return 0.0
        most = float(np.linalg.norm(self.cp.port.positions() - self.cp.X_S, axis=1).max(initial=0.0))
        return self._max(most) / self.scene.d50

    def free_grains_in_shell(self):
        """Free grains other than the shell's own whose centre is more than half-way into the shell (the DEM zone is too
        small; grains at the core's edge step over its boundary by a hair all the time), below
        the rock's initial top (a grain thrown up over the shell is in the air, not in it)."""
        if self.overlap is None:
            return 0
        p, n = self.sim.p, self.sim.domain.owned_rows()
        free = (p.flags[:n] & DRIVEN) == 0
        if self.cp is not None:   # (the bridging shell's own grains are free too: tied, not driven)
            free[self.cp.port.rows()] = False
        inside = (self.overlap.depth(p.x[:n]) > 0.5 * self.overlap.thickness) & (p.x[:n, 2] < self._z_top)
        return self._sum(int(np.sum(free & inside)))

    def record(self, cont_energy=0.0):
        """One history row (rank 0; spread: every rank, collective); ``cont_energy``: the far
        field's kinetic + strain energy (J)."""
        sc, sim, pile = self.scene, self.sim, self.pile
        full = 1.0 / sc.fraction
        tip, total = full * pile.tip_force[2], full * pile.force[2]
        qb = tip / (math.pi * sc.diameter**2 / 4)
        L = sim.energy_balance()
        row = {"time_s": sim.time, "pile_disp_m": self.tip0 - float(pile.point[2]),
               "shoulder_depth_D": self.shoulder_depth() / sc.diameter,
               "F_tip_N": tip, "F_shaft_N": total - tip, "F_total_N": total, "q_b_Pa": qb,
               "F_radial_N": float(np.hypot(pile.force[0], pile.force[1])),
               "bonds_broken": self.info["bonds"] - sim.intact_bonds(),
               "inertial_number": sc.inertial_number(max(qb, sc.p0)),
               "kinetic_J": L["kinetic_translation"] + L["kinetic_rotation"], "strain_J": L["strain"],
               "dissipated_J": L["dissipated"], "pile_work_J": L["work_walls"], "continuum_J": cont_energy,
               "shell_disp_d50": self.shell_displacement(), "contacts_pile": pile.contacts,
               "wall_s": time.perf_counter() - self.t_start}
        self.rows.append(row)
        n = self._owned()
        self._overlap_max = max(self._overlap_max,
                                self._max(float(np.max(pile.overlap_check(sim.p.x[:n], sim.p.r[:n]), initial=0.0))))
        n_in = self.free_grains_in_shell()
        if n_in and not self.warned_shell:
            self.warned_shell = True
            self.log(f"pile: WARNING {n_in} free grains have entered the coupling shell at shoulder depth "
                     f"{row['shoulder_depth_D']:.2f} D: the DEM zone is too small (raise dem_radius/dem_depth).")
        return row

    def pile_overlap_max(self):
        """Deepest pile-grain overlap seen at the recorded rows, in d50 S."""
        return self._overlap_max / self.scene.d50

    # ------------------------------------------------------------------ jacking
    def run(self, records=200, callback=None, progress=False, max_steps=None, checkpoint=None, case_state=None):
        """Jack the pile from above the surface until the shoulder is ``scene.depth`` D below
        it (or until ``max_steps`` DEM steps since the start); record ``records`` rows on the
        way (rows are spaced for the whole depth). ``checkpoint``: a
        femdem.io.checkpoint.Checkpoints on every rank; at a record where it is due (or after
        SIGTERM / Ctrl-C on any rank) the run's ``state()`` is saved, with
        ``case_state()`` (rank 0) under "case", and after a signal the run exits. A resumed
        run continues the loop where it was saved. Returns the history rows (rank 0; []
        elsewhere)."""
        sc = self.scene
        if self.finished and max_steps is None:   # a resumed run that had already ended
            self.t_jack = 0.0
            self.wall = time.perf_counter() - self.t_start
            return self.rows
        dem = self.rank0 or self.spread   # this rank steps (part of) the DEM
        dt = self.comm.bcast(self.sim.dt if self.rank0 else None, root=0)
        n_sub = self.cp.n if self.cp is not None else 1
        travel = self.comm.bcast((self.tip0 - self.surface0 + sc.cone_height() + sc.depth * sc.diameter)
                                 if self.rank0 else None, root=0)
        total = int(math.ceil(travel / (sc.velocity * dt)))
        self.total_steps = total
        every = max(1, total // (records * n_sub))    # continuum steps per record
        bar = None
        if progress and self.rank0:
            from ..io.progress import progress_bar
            bar = progress_bar(total, "pile")
        t_ramp = sc.ramp * sc.diameter / sc.velocity * 2.0   # travel during the ramp = ramp D
        k = self._k
        if bar is not None and k:
            bar.update(k * n_sub)
        if k == 0:   # (a resumed run keeps the timers of the part before)
            if dem:
                self.sim.reset_timers()
            if self.cp is not None:
                self.cp.timers.reset()   # (the DEM's timer on rank 0)
        if checkpoint is not None:
            checkpoint.rearm()   # (the FEM far field's PETSc took SIGTERM over when it started)
        t_loop = time.perf_counter()
        while True:
            done = None
            m = 1
            if dem:
                elapsed = self.sim.time - self.t_jack0
                v = sc.velocity * min(1.0, elapsed / t_ramp) if t_ramp > 0 else sc.velocity
                v = max(v, 0.01 * sc.velocity) if elapsed == 0 else v
                self.pile.velocity[:] = (0.0, 0.0, -v)
                if v == sc.velocity:
                    m = every - k % every   # past the ramp: straight on to the next record
            m = self.comm.bcast(m if self.rank0 else None, root=0)
            if self.cp is not None:   # (stops early, at the end of a coupled step, if the DEM step is outgrown)
                m = self.cp.run(m, until=lambda: self.sim.outgrown is not None)
            elif dem:    # all-DEM on rank 0: the other ranks only take part in the collectives
                self.sim.run(m)
            # (from rank 0: the ranks without DEM keep the same count)
            outgrown = self.comm.bcast(self.sim.outgrown if self.rank0 else None, root=0)
            k += m
            if outgrown:
                self._stop_outgrown(outgrown, checkpoint, k, n_sub, case_state, bar)
            if bar is not None:
                bar.update(n_sub * m)
            if k % every == 0:
                ce = 0.0
                if self.cont is not None:
                    e = self.cont.energy()   # collective
                    ce = e["kinetic"] + e["strain"]
                if dem:
                    t0 = time.perf_counter()
                    row = self.record(ce)
                    done = row["shoulder_depth_D"] >= sc.depth or (max_steps is not None and k * n_sub >= max_steps)
                    if callback:   # (spread: on every rank, which may gather the scene)
                        callback(self, row)
                    self.sim.timers["output"] += time.perf_counter() - t0
                done = self.comm.bcast(done, root=0)
                self._k, self.finished = k, bool(done)
                if checkpoint is not None and not done:
                    self._offer(checkpoint, k * n_sub, case_state)
                if done:
                    break
        if bar is not None:
            bar.close()
        self.t_jack = time.perf_counter() - t_loop
        self.wall = time.perf_counter() - self.t_start
        return self.rows

    def _stop_outgrown(self, why, checkpoint, k, n_sub, case_state, bar):
        """The DEM's fixed step no longer holds: save the run (at the end of a coupled step,
        so it is consistent) and stop with StepOutgrownError on every rank; a run resumed from
        that checkpoint re-derives the steps (_restore). Collective."""
        from ..errors import StepOutgrownError
        if bar is not None:
            bar.close()
        self._k = k
        where = "no checkpoint (pass a Checkpoints to run())"
        if checkpoint is not None:
            self.save(checkpoint, k * n_sub, case_state)
            where = f"checkpoint written to {checkpoint.path}; run the same command with --resume to go on " \
                    "with the step re-derived"
        raise StepOutgrownError(f"{why} pile: stopped at the end of the coupled step, {where}.")

    def _offer(self, checkpoint, steps, case_state):
        """Save when due on any rank; exit after a signal on any rank (collective)."""
        def save():
            t0 = time.perf_counter()
            self.save(checkpoint, steps, case_state)
            if self.rank0:
                self.sim.timers["output"] += time.perf_counter() - t0
        checkpoint.offer_together(self.comm, steps, save)

    # ------------------------------------------------------------------ results
    def force_at(self, depth_D=1.0):
        """Total pile force (N, full pile) when the shoulder is ``depth_D`` below the surface
        (interpolated), or at the deepest point reached."""
        z = np.array([r["shoulder_depth_D"] for r in self.rows])
        F = np.array([r["F_total_N"] for r in self.rows])
        if z.max() < depth_D:
            return float(F[-1]), float(z.max())
        return float(np.interp(depth_D, z, F)), float(depth_D)

    def mean_force(self, lo_D=0.0, hi_D=1.0, column="F_total_N"):
        """Mean of a history column (default the total pile force, N, full pile) over shoulder
        depths lo_D..hi_D (D), from the history interpolated on a uniform depth grid: at
        coarse S the force at one depth jumps with single grain failures, the mean over a
        diameter does not."""
        z = np.array([r["shoulder_depth_D"] for r in self.rows])
        F = np.array([r[column] for r in self.rows])
        return mean_over_depth(z, F, lo_D, min(hi_D, float(z.max())))

    def cavity_check(self, strength, lo_D=0.5, hi_D=1.0):
        """The tip resistance q_b = F_tip / (pi D^2 / 4), averaged over shoulder depths
        lo_D..hi_D (D), against Vesic's spherical cavity-expansion estimate from this rock's
        own c and phi (``strength``, from ``rock_strength``) and G = E / (2 (1 + nu)) of the
        small-strain test, at the in-situ mean stress p0 with no plastic compaction (which
        would lower the estimate). Rank 0. Returns a dict (Pa)."""
        from .cavity import cavity_tip_resistance
        el = self.elastic or far_field_constants(self.scene, self.cache_dir)
        G = el["E"] / (2.0 * (1.0 + el["nu"]))
        est, I_rr = cavity_tip_resistance(strength["c_Pa"], math.radians(strength["phi_deg"]), G, self.scene.p0)
        q_b = self.mean_force(lo_D, hi_D, column="q_b_Pa")
        return {"q_b_measured_Pa": q_b, "over_shoulder_depth_D": [lo_D, min(hi_D, self.rows[-1]["shoulder_depth_D"])],
                "q_b_cavity_Pa": est, "rigidity_index": I_rr, "G_Pa": G, "c_Pa": strength["c_Pa"],
                "phi_deg": strength["phi_deg"], "ratio": q_b / est}

    def energy(self):
        """Energy closure (collective): created / pile work, and the pieces (J)."""
        # the scale: the work done on the rock by walls (the pile; a chamber servo) and the surcharge
        dem = self.sim.energy_balance() if self.rank0 or self.spread else None
        work = (dem["work_walls"], dem["work_walls"] + dem["work_external"]) if dem is not None else None
        if self.cp is not None:
            bal = self.cp.energy_balance()
            work = self.comm.bcast(work, root=0)
            return {"created_J": bal["created"], "pile_work_J": work[0], "boundary_work_J": work[1],
                    "relative": bal["created"] / max(work[1], 1e-300),
                    "continuum_J": bal["continuum_energy"], "interface_work_J": bal["interface_work"]}
        if not self.rank0:
            return None
        return {"created_J": dem["created"], "pile_work_J": work[0], "boundary_work_J": work[1],
                "relative": dem["created"] / max(work[1], 1e-300)}

    def timers(self):
        """Wall time by phase (s) on this rank: the DEM's, the continuum's and the coupling's
        (one femdem.timing.Timer; on ranks other than 0 only the continuum and exchange, unless
        the DEM is spread)."""
        if self.rank0 or self.spread:
            return dict(self.sim.timers)
        return dict(self.cp.timers) if self.cp is not None else {}
