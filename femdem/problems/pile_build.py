"""The pile scene built in stages, each a function of the scene and what the stage before
made: the bonded rock (``Rock``: carved from a box sample, consolidated to p0 in its
container), the pile wall placed on the rock's surface (``pile_wall``, ``place_pile``) and the
elastic far field with its overlap shell (``far_field``). docs/pile.md says what was chosen and
why."""

import math

import numpy as np

from ..dem import BondDamageLaw, Cylinder, DeadLoad, Plane, Servo, Simulation
from ..dem.sample import Sample, solid_volume
from ..dem.servo import Area, Length
from ..dem.walls import cone_pile
from ..errors import InputError
from ..io.cache import SAMPLES, samples_dir
from .element_tests import rock_sample


# ---------------------------------------------------------------------- the rock
def carve(sample, radius, sector, lo, z0=-np.inf):
    """The grains of a box ``sample`` (shifted by ``lo``) wholly inside the vertical cylinder
    of ``radius`` about the z axis and above ``z0`` (m); bonds between kept grains. Returns
    (x, r, bonds, length scales)."""
    x = sample.x + lo
    rho = np.hypot(x[:, 0], x[:, 1])
    keep = (rho + sample.r <= radius) & (x[:, 2] - sample.r >= z0)
    new = np.full(sample.r.size, -1, np.int64)
    new[keep] = np.arange(int(keep.sum()))
    b = sample.bonds
    both = keep[b[:, 0]] & keep[b[:, 1]] if b.size else np.zeros(0, bool)
    return x[keep], sample.r[keep], new[b[both]], sample.length_scale[keep]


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
        box = rock_sample(
            rock,
            size,
            porosity=scene.porosity,
            seed=scene.seed,
            cache_dir=cache_dir,
            grade=scene.grade(centre=-lo[:2]),  # (the box's frame: the axis at -lo)
        )
        x, r, bonds, ls = carve(box, R, s, lo, z0=z_top - H if Hb > H else -np.inf)
        self.box_porosity = box.porosity
        zlo = np.array([0.0 if s == 90.0 else -R, 0.0 if s < 360.0 else -R, z_top - H])
        self.sample = Sample(
            x, r, zlo, np.array([R, R, z_top]), box.porosity, bonds=bonds, length_scale=ls
        )
        self.radius, self.depth, self.z0, self.z_top = R, H, z_top - H, z_top
        frictionless = {"mu": 0.0}
        self.cylinder = Cylinder(
            [0, 0, self.z0], [0, 0, 1], R, -R, 2 * H, material=frictionless, name="chamber"
        )
        self.base = Plane([0, 0, self.z0], [0, 0, 1], material=frictionless, name="base")
        self.top = Plane([0, 0, z_top], [0, 0, -1], material=frictionless, name="platen")
        self.symmetry = []
        if s == 90.0:
            self.symmetry.append(Plane([0, 0, 0], [1, 0, 0], material=frictionless, name="sym_x0"))
        if s < 360.0:
            self.symmetry.append(Plane([0, 0, 0], [0, 1, 0], material=frictionless, name="sym_y0"))
        self.law = BondDamageLaw(rock)
        walls = [self.cylinder, self.base, self.top, *self.symmetry]
        self.sim = Simulation(
            self.sample.particles(rock.density),
            self.law,
            walls,
            local_damping=scene.local_damping,
            safety=scene.safety,
            initial_wall_overlap=1.0,
            step_bound=scene.step_bound,
        )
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
        sim.servos = [
            Servo(self.cylinder, p0, relax=0.05, vmax=vmax),
            Servo(
                self.top,
                p0,
                area=Area(
                    self.scene.fraction * math.pi,
                    Length.radius(self.cylinder),
                    Length.radius(self.cylinder),
                ),
                relax=0.05,
                vmax=vmax,
            ),
        ]
        steps = 0
        while True:
            sim.run(check)
            steps += check
            err = [abs(s.stress() / p0 - 1.0) for s in sim.servos]
            if max(err) < tol:
                break
            if steps >= max_steps:
                raise InputError(
                    f"pile: the rock did not consolidate to p0 = {p0:g} Pa in {max_steps} steps "
                    f"(stresses {[s.stress() for s in sim.servos]} Pa)."
                )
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
        self.porosity = sector_porosity(
            x, r, self.radius, self.z0, float(np.max(x[:, 2] + r)), self.scene.sector
        )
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
        reach = 0.5 * self.scene.d50  # a membrane bridges pores narrower than a grain
        # the upper half can be seen
        for i in np.flatnonzero(p.x[:, 2] > self.z_top - 0.5 * self.depth):
            d2 = (X - p.x[i, 0]) ** 2 + (Y - p.x[i, 1]) ** 2
            z = p.x[i, 2] + np.sqrt(np.maximum(p.r[i] ** 2 - d2, 0.0))
            hit = (d2 < (p.r[i] + reach) ** 2) & (z > top)
            top[hit], who[hit] = z[hit], i
        seen = who[who >= 0]  # squares at the walls, where grains sit a radius off, see none
        rows, squares = np.unique(seen, return_counts=True)
        forces = np.zeros((rows.size, 3))
        forces[:, 2] = -q * self.area_top() * squares / seen.size
        self.sim.add_fix(DeadLoad(p.ids[rows], forces, name="surcharge"))
        self.surcharge_grains = int(rows.size)
        return self.surcharge_grains

    def surface(self, within):
        """Height of the rock's top (m): the highest grain top within ``within`` of the axis."""
        x, r = self.sim.p.x, self.sim.p.r
        near = np.hypot(x[:, 0], x[:, 1]) < within
        return float(np.max((x[:, 2] + r)[near]))


# ---------------------------------------------------------------------- the pile
def pile_wall(scene, surface):
    """The pile (a cone_pile wall) with its tip 0.02 D above ``surface`` (m), 4 D longer
    than the DEM zone is deep, of the scene's contact modulus and friction."""
    D, H = scene.diameter, scene.lengths()[1]
    mat = {"E_mod": scene.pile_E, "kappa": 1.0, "mu": scene.pile_mu}
    return cone_pile(D, surface + 0.02 * D, scene.apex_angle, length=4 * D + H, material=mat)


def place_pile(rock):
    """(The rock's surface near the axis, the pile's drop), m: the pile of ``pile_wall`` is
    lowered until a grain is 0.01 D from its surface (no travel through air); the clearance
    shrinks as the pile goes down, so the drop is bisected (on the whole rock)."""
    D, d = rock.scene.diameter, rock.scene.d50
    surface = rock.surface(0.5 * D + 2 * d)
    pile = pile_wall(rock.scene, surface)
    p = rock.sim.p
    x = p.x.copy()

    def clear(drop):
        x[:, 2] = p.x[:, 2] + drop  # the grains raised = the pile lowered
        return float(np.min(pile.signed_distance(x) - p.r))

    lo, hi = 0.0, surface + 0.02 * D - float(np.min(p.x[:, 2]))
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if clear(mid) > 0.01 * D else (lo, mid)
    return surface, lo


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
    rc, zb = R - t, Hc - H + t  # the core: r < rc, z > zb
    rho = scene.rock.density * (1.0 - scene.porosity)
    damping = math.pi * math.sqrt(E / rho) / Hc
    h = scene.mesh_size * t
    overlap = Overlap(cylinder_core(rc, zb), thickness=t)
    if backend == "fem":
        from meshes import load, pile_chamber

        from ..continuum.fem import FEMContinuum

        path = pile_chamber.build(
            R=Rc,
            H=Hc,
            r_dem=rc,
            d_dem=Hc - zb,
            t=t,
            size=h,
            growth=0.25,
            comm=comm,
            angle=scene.sector,
        )
        md = load(path, comm)
        check_mesh_tags(md, overlap, comm)
        bcs = chamber_bcs(scene.sector, "base", scene.outer)
        cont = FEMContinuum(md, E, nu, rho=rho, bcs=bcs, mode="dynamic", damping=damping)
    elif backend == "fdm":
        # the axis filled by a square block a quarter (no hole: the thin slivers beside a
        # hole would set the grid's stable step), its zones at most h / 2 wide, blended out
        # to rc
        quarters = int(scene.sector // 90)
        n = max(1, int(math.ceil(math.pi * R / (4.0 * h))))  # square zones a side
        rs = np.concatenate(
            [
                [rc, R],
                graded(R, Rc, max(4, int(math.ceil(math.log(Rc / R) / math.log(1.3)))), 1.3)[1:],
            ]
        )
        nzc = max(2, int(math.ceil((Hc - zb) / h)))
        below = graded(
            0.0, zb - t, max(3, int(math.ceil(math.log(Hc / H) / math.log(1.3)))), 1.0 / 1.3
        )
        zs = np.concatenate([below, [zb], np.linspace(zb, Hc, nzc + 1)[1:]])
        square = min(0.5 * n * h, 0.55 * rc)
        grid = sector_grid(rs, zs, scene.sector, 2 * quarters * n, square=square)
        bcs = chamber_bcs(scene.sector, "bottom", scene.outer)
        cont = FDMContinuum(
            grid, E, nu, rho=rho, bcs=bcs, mode="dynamic", damping=damping, comm=comm
        )
    else:
        raise InputError(f"pile: 'continuum' must be 'fem' or 'fdm', got {backend!r}.")
    return cont, overlap


def check_mesh_tags(md, overlap, comm):
    """Refuse a chamber mesh whose "dem" and "overlap" volumes are not the DEM core and shell."""
    from dolfinx import mesh as dmesh

    groups = {k: v.tag for k, v in md.physical_groups.items()}
    for name in ("dem", "overlap", "far"):
        if name not in groups:
            raise InputError(
                f"pile: the chamber mesh has no volume group '{name}' (it has {sorted(groups)}); "
                "build it with meshes/pile_chamber.py."
            )
    msh, tags = md.mesh, md.cell_tags
    bad = 0
    for name, lo, hi in (
        ("dem", -np.inf, 0.0),
        ("overlap", 0.0, overlap.thickness),
        ("far", overlap.thickness, np.inf),
    ):
        cells = tags.find(groups[name])
        mid = dmesh.compute_midpoints(msh, 3, cells)
        d = overlap.depth(mid)
        tol = 1e-9 * overlap.thickness
        bad += int(np.sum((d < lo - tol) | (d > hi + tol)))
    bad = comm.allreduce(bad)
    if bad:
        raise InputError(
            f"pile: {bad} cells of the chamber mesh lie outside the region their tag names (dem, "
            "overlap, far) for this DEM zone; rebuild the mesh with this scene's r_dem, d_dem and "
            "t."
        )
