"""Element tests of the bonded soft rock (docs/theory.md, section 2): a bonded sample consolidated
by servo-controlled walls, then compressed isotropically or sheared triaxially. Two cells:
the paper's upright cylinder between two platens inside a cylindrical wall
(``CylinderCell``), and a prism or cube between six plane walls (``TriaxialCell``). Used by
cases/isotropic.py and cases/triaxial.py and by the tests.

Choices where the issue is silent:
- Grain-wall contacts are either the authors' (``walls="authors"``: linear, E_mod 1e10 Pa,
  kn/ks = 1, frictionless, acting from a gap of 0.2 d00, as in their PFC decks) or the
  grains' own unbonded linear contact made frictionless (``walls="plain"``).
- Isotropic compression after consolidation is strain-controlled (all walls move in at
  the same strain rate): a stress-controlled ramp could not show the stress loss of Fig. 1.
- Quasi-static loading with PFC's local damping 0.7, the authors' consolidation damping.
- Stresses are wall normal forces over the current face areas; strains are engineering
  strains from the wall positions (compression positive); a cylinder's radial strain is
  that of its diameter.
- The inertial number of a test is I = rate d sqrt(density / sigma), d the mean grain
  diameter and sigma the confinement (the lowest mean stress of the test, so the largest I).
"""

import hashlib
import json
import os

import numpy as np

from ..dem import BondDamageLaw, Cylinder, Plane, Servo, Simulation
from ..dem.sample import Sample, coordination, radius_expansion
from ..dem.servo import Area, Length
from ..errors import InputError, StepOutgrownError, positive
from ..io.arguments import fits_in_memory
from .runner import run_records

WALLS = ("authors", "plain")
MIN_GRAINS_ACROSS = 5  # a cylinder narrower than this many median grains is refused


def wall_contact(rock, walls):
    """(material, activation gap m) of the grain-wall contacts: "authors" (linear, E_mod
    1e10 Pa, kn/ks 1, frictionless, from a gap of 0.2 d00) or "plain" (the grains'
    unbonded linear contact, frictionless, on touch)."""
    if walls == "authors":
        return {"mu": 0.0, "E_mod": 1e10, "kappa": 1.0}, 0.2 * rock.d00
    if walls == "plain":
        return {"mu": 0.0}, 0.0
    raise InputError(f"element tests: 'walls' must be one of {WALLS}, got {walls!r}.")


def check_cylinder(rock, diameter, owner="element tests", what="a cylinder", grains=None):
    """Refuse a cylinder (``what``: or another sample) of ``diameter`` m under ``grains``
    (default MIN_GRAINS_ACROSS) median grains of ``rock`` across."""
    pct, d = rock.sizes()
    d50 = float(np.interp(50.0, pct, d))
    grains = MIN_GRAINS_ACROSS if grains is None else grains
    if diameter < grains * d50:
        raise InputError(
            f"{owner}: {what} {diameter * 1e3:.3g} mm across holds {diameter / d50:.1f} median "
            "grains "
            f"(d50 {d50 * 1e6:.0f} um); give at least {grains * d50 * 1e3:.3g} mm across "
            f"({grains} grains) or a smaller upscaling factor."
        )


# what a bonded grain holds in memory, its own arrays and its listed pairs' histories and
# records (about 7 to 14 pairs of 25 + 6 values), rounded up
GRAIN_BYTES = 4096


def grain_count(rock, volume, porosity):
    """About how many grains of ``rock`` fill ``volume`` (m^3) at ``porosity``: the solid
    volume over the grains' volume, the PSD read as mass fractions between its points (827
    a mm^3 for the Maastricht rock at S = 1 and n = 0.52)."""
    pct, d = rock.sizes()
    mid = 0.5 * (d[1:] + d[:-1])
    return float(volume * (1.0 - porosity) * np.sum(np.diff(pct) / 100.0 / (np.pi * mid**3 / 6.0)))


def check_sample_size(
    rock, volume, porosity, owner="rock_sample", fix="a larger upscaling S or a smaller sample"
):
    """Refuse, before anything is allocated, a sample whose grains would take more than half
    of this machine's memory (``GRAIN_BYTES`` a grain); ``owner`` and ``fix`` name the
    parameters as the caller's user typed them. Returns the estimated grain count."""
    if not 0.0 < porosity < 1.0:
        raise InputError(f"{owner}: the porosity must lie in (0, 1), got {porosity:g}.")
    n = grain_count(rock, volume, porosity)
    fits, memory = fits_in_memory(n, GRAIN_BYTES)
    if not fits:
        raise InputError(
            f"{owner}: the sample would hold about {n:.3g} grains, about "
            f"{n * GRAIN_BYTES / 2**30:.3g} GiB "
            f"at {GRAIN_BYTES} B a grain, more than half of this machine's {memory / 2**30:.3g} "
            "GiB; "
            f"give {fix}."
        )
    return n


# what an element test's run-time estimate stands on, measured on the paper's 1.2 x 2.4 mm
# cylinder (docs/element_tests.md: 2 million steps for 10 % axial strain at 12.5/s): the
# bonded rock's DEM step at S = 1 (it grows as S), and one thread's bonded particle-steps per second
STEP_AT_S1 = 4.0e-9  # s
PARTICLE_STEPS_PER_S = 1.5e6


def run_hours(rock, grains, strain, rates, tests):
    """Estimated wall time (h) of ``tests`` tests in turn on one thread, each of ``grains``
    grains loaded to ``strain`` at every rate of ``rates`` (1/s) in turn."""
    steps = sum(strain / (r * STEP_AT_S1 * rock.scale) for r in rates)
    return tests * steps * grains / PARTICLE_STEPS_PER_S / 3600.0


def add_rock_options(parser):
    """The element cases' rock and law options on an argparse ``parser``: --scale, --porosity,
    --seed, --handover, --update, --no-spin-lock, --g-b, --samples (``rock_from`` reads them)."""
    from ..io.arguments import count, number
    from ..io.cache import cache_folder

    parser.add_argument(
        "--scale",
        type=number(
            float,
            lo=0.25,
            hi=50.0,
            hint="S below 1 makes grains finer than the "
            "rock's; the sample's size is checked against S next",
        ),
        default=1.0,
        help="particle upscaling factor S",
    )
    parser.add_argument(
        "--porosity",
        type=number(
            float, lo=0.36, hi=0.9, hint="radius expansion packs spheres no denser than about 0.36"
        ),
        default=0.52,
    )
    parser.add_argument("--seed", type=count(0), default=0)
    parser.add_argument(
        "--handover",
        choices=("break", "damage"),
        default="damage",
        help="when the unbonded contact joins a bond (femdem/dem/softrock/law.py)",
    )
    parser.add_argument(
        "--update",
        choices=("closest-point", "authors"),
        default="closest-point",
        help="the bonds' plastic update: closest-point return, or the authors' PFC rule",
    )
    parser.add_argument(
        "--no-spin-lock", action="store_true", help="grains keep their spins when their bonds go"
    )
    parser.add_argument(
        "--g-b",
        type=number(float, lo=0.05, hi=2.0, hint="below it most grains are left without a bond"),
        default=None,
        help="bond installation gap / d00 (default: the calibration's 0.4)",
    )
    parser.add_argument(
        "--samples", default=cache_folder("samples"), help="folder that caches generated samples"
    )


def rock_from(args):
    """(SoftRock, BondDamageLaw options) from the options of ``add_rock_options``."""
    from dataclasses import replace

    from ..dem.softrock import SoftRock

    rock = SoftRock().upscaled(args.scale)
    if args.g_b is not None:
        rock = replace(rock, g_b_over_d00=positive("element tests", "--g-b", args.g_b))
    return rock, {
        "handover": args.handover,
        "update": args.update,
        "lock_spins": not args.no_spin_lock,
    }


def rock_sample(
    rock,
    size,
    porosity=0.52,
    seed=0,
    cache_dir=None,
    shape="box",
    remove_floating=True,
    grade=None,
):
    """A bonded sample of ``rock`` (a SoftRock) filling the box 0..size (m, 3 values), or
    with ``shape="cylinder"`` the upright cylinder inscribed in it, at ``porosity``, bonds
    installed at gap <= g_b (times the pair's scale in a sample graded by ``grade``,
    ``femdem.dem.grading``) and (``remove_floating``) the grains left without a bond
    removed. Kept as .npz in ``cache_dir`` (when given) under a name made from its
    parameters, so it is generated once."""
    size = np.asarray(size, float)
    if shape == "cylinder":
        check_cylinder(rock, float(size[0]), "rock_sample")
    check_sample_size(
        rock, float(np.prod(size)) * (np.pi / 4.0 if shape == "cylinder" else 1.0), porosity
    )
    key = {
        "size": size.tolist(),
        "porosity": porosity,
        "seed": seed,
        "scale": rock.scale,
        "psd": np.asarray(rock.psd, float).tolist(),
        "g_b": rock.g_b,
        "mu": rock.mu,
    }
    # a box kept whole keeps the key it had before these options
    if shape != "box" or remove_floating:
        key.update(shape=shape, remove_floating=bool(remove_floating))
    if grade is not None:
        key.update(grade=grade.describe())
    key = json.dumps(key, sort_keys=True)
    path = None
    if cache_dir:
        os.makedirs(cache_dir, exist_ok=True)
        path = os.path.join(
            cache_dir, "sample_" + hashlib.sha1(key.encode()).hexdigest()[:12] + ".npz"
        )
        if os.path.exists(path):
            return Sample.load(path)
    s = radius_expansion(
        np.zeros(3),
        size,
        porosity,
        psd=rock.psd,
        scale=rock.scale,
        mu=rock.mu,
        density=rock.density,
        seed=seed,
        shape=shape,
        grade=grade,
    )
    s.install_bonds(rock.g_b)
    if remove_floating:
        s.remove_floating()
    if path:
        s.save(path)
    return s


class _Cell:
    """What both cells share: the law and Simulation, consolidation, strains, bond counts."""

    def _start(self, sample, rock, far_field, local_damping, safety, law_options, comm):
        name = type(self).__name__
        if not isinstance(far_field, (bool, np.bool_)):
            raise InputError(f"{name}: 'far_field' must be True or False, got {far_field!r}.")
        for key, value, lo, hi in (
            ("local_damping", local_damping, 0.0, 0.99),
            ("safety", safety, 1e-3, 1.0),
        ):
            if (
                isinstance(value, bool)
                or not isinstance(value, (int, float))
                or not lo <= value <= hi
            ):
                raise InputError(
                    f"{name}: '{key}' must be a number in [{lo:g}, {hi:g}], got {value!r}."
                )
        self.rock = rock
        self.law = BondDamageLaw(rock, far_field=far_field, **law_options)
        options = dict(local_damping=local_damping, safety=safety, initial_wall_overlap=1.0)
        if comm is None or comm.size == 1:
            self.sim = Simulation(sample.particles(rock.density), self.law, self.walls, **options)
        else:  # the DEM over the ranks of comm (rank 0's sample; every call below is collective)
            from ..dem.distributed import DistributedSimulation

            self.sim = DistributedSimulation(
                comm,
                sample.particles(rock.density) if comm.rank == 0 else None,
                self.law,
                self.walls,
                **options,
            )
        self.bonds0 = self.sim.install_bonds(sample.bonds)
        self.sim.set_dt(None)
        self.L0 = self.lengths()
        self.d_mean = 2.0 * float(np.mean(sample.r))

    def strains(self):
        """Engineering strains per axis since the reference lengths (compression positive)."""
        return 1.0 - self.lengths() / self.L0

    def volume_ratio(self):
        """Current volume over the reference volume."""
        return float(np.prod(self.lengths() / self.L0))

    def broken(self):
        return self.bonds0 - self.sim.intact_bonds()

    def set_reference(self):
        self.L0 = self.lengths()

    def coordination(self):
        """Coordination numbers now (``femdem.dem.sample.coordination``): bonds, touching
        and far-field pairs per grain, and the fraction of grains with none."""
        sim = self.sim
        p = sim.scene_particles()
        bonds = sim.domain.concat(sim.p.ids[sim.bonded_pairs()])  # by grain id, from every rank
        return coordination(
            p.x, p.r, p.index_of(bonds), self.law.linear.interaction_range, p.length_scale
        )

    def inertial_number(self, rate, stress):
        """I = rate d sqrt(density / stress): rate 1/s, stress Pa, d the mean grain diameter."""
        return float(rate * self.d_mean * np.sqrt(self.rock.density / stress))

    def consolidation_speed(self):
        """The servos' top speed while the sample is brought to a pressure, m/s: at most 2e-5
        d00 per step (walls that meet the grains faster make the ledger, and the sample, ring)."""
        return 2e-5 * self.rock.d00 / self.sim.dt

    def consolidate(self, pressure, tol=0.01, max_steps=200000, check=200):
        """Servo all walls to ``pressure`` (Pa) until every axis is within ``tol`` of it
        (checked every ``check`` steps); returns the steps taken. Raises InputError when
        ``max_steps`` do not reach it."""
        positive("consolidate", "pressure", pressure)
        self.servo(range(3), pressure, self.consolidation_speed())
        for k in range(0, max_steps, check):
            self.sim.run(check)
            if np.all(np.abs(self.stresses() / pressure - 1.0) < tol):
                self.sim.servos = []
                self.move(range(3), 0.0)
                return k + check
        raise InputError(
            f"consolidate: the walls did not reach {pressure:.4g} Pa within {max_steps} steps "
            f"(stresses {self.stresses()} Pa); raise max_steps or lower the pressure."
        )


class TriaxialCell(_Cell):
    """The sample between six frictionless walls (x0, x1, y0, y1, z0, z1) under the soft-rock
    law; ``far_field=False`` drops g_a; ``walls`` the grain-wall contact (``wall_contact``);
    ``comm``: with more than one rank, the DEM is spread over them (DistributedSimulation).
    Stresses and strains are compression positive."""

    def __init__(
        self,
        sample,
        rock,
        far_field=True,
        local_damping=0.7,
        safety=0.5,
        walls="plain",
        comm=None,
        **law_options,
    ):
        material, gap = wall_contact(rock, walls)
        # the walls stand back by their activation gap: contacts start at the sample's faces
        self.gap = gap
        lo, hi = sample.lo - gap, sample.hi + gap
        self.walls = []
        for a, name in enumerate("xyz"):
            e = np.eye(3)[a]
            self.walls += [
                Plane(lo, e, material=material, gap=gap, name=name + "0"),
                Plane(hi, -e, material=material, gap=gap, name=name + "1"),
            ]
        self._start(sample, rock, far_field, local_damping, safety, law_options, comm)

    def lengths(self):
        """Current sample dimensions (m, 3): between the walls, less their activation gaps."""
        return np.array(
            [
                self.walls[2 * a + 1].point[a] - self.walls[2 * a].point[a] - 2 * self.gap
                for a in range(3)
            ]
        )

    def area_of(self, a):
        """The area normal to axis ``a`` as the product of the other two cell lengths, read
        off the walls as they move (a servo Area)."""
        b, c = [q for q in range(3) if q != a]
        return Area(
            1.0,
            *(
                Length.gap(self.walls[2 * q], self.walls[2 * q + 1], q, -2 * self.gap)
                for q in (b, c)
            ),
        )

    def areas(self):
        L = self.lengths()
        return np.array([L[1] * L[2], L[0] * L[2], L[0] * L[1]])

    def stresses(self):
        """Mean normal stress on each axis's two walls (Pa, compression positive)."""
        A = self.areas()
        return np.array(
            [
                0.5 * (self.walls[2 * a].normal_force + self.walls[2 * a + 1].normal_force) / A[a]
                for a in range(3)
            ]
        )

    def move(self, axes, rate):
        """Walls of ``axes`` move in at the strain rate ``rate`` (1/s, of the current length)."""
        L = self.lengths()
        for a in axes:
            v = 0.5 * rate * L[a]
            self.walls[2 * a].velocity = v * np.eye(3)[a]
            self.walls[2 * a + 1].velocity = -v * np.eye(3)[a]

    def servo(self, axes, target, vmax):
        """Servo control of the walls of ``axes`` to ``target`` (Pa); speed at most vmax (m/s)."""
        servos = []
        for a in axes:
            for w in (self.walls[2 * a], self.walls[2 * a + 1]):
                servos.append(Servo(w, target, area=self.area_of(a), relax=0.05, vmax=vmax))
        self.sim.servos = servos


class CylinderCell(_Cell):
    """The paper's sample: an upright cylinder between two platens (z0, z1) inside a
    cylindrical wall ("side"), all frictionless, under the soft-rock law. Axes 0 and 1 both
    stand for the radial direction (the diameter), axis 2 for the axial; stresses and
    strains are compression positive. ``walls``: the grain-wall contact (``wall_contact``);
    ``comm``: with more than one rank, the DEM is spread over them (DistributedSimulation)."""

    def __init__(
        self,
        sample,
        rock,
        far_field=True,
        local_damping=0.7,
        safety=0.5,
        walls="authors",
        comm=None,
        **law_options,
    ):
        if sample.shape != "cylinder":
            raise InputError(
                "CylinderCell: the sample must be a cylinder (radius_expansion(..., "
                "shape='cylinder')); use TriaxialCell for a box."
            )
        (cx, cy), R = sample.cylinder
        check_cylinder(rock, 2 * R, "CylinderCell")
        z0, z1 = float(sample.lo[2]), float(sample.hi[2])
        material, gap = wall_contact(rock, walls)
        # the walls stand back by their activation gap: contacts start at the sample's faces
        self.gap = gap
        self.walls = [
            Plane([cx, cy, z0 - gap], [0, 0, 1], material=material, gap=gap, name="z0"),
            Plane([cx, cy, z1 + gap], [0, 0, -1], material=material, gap=gap, name="z1"),
            Cylinder(
                [cx, cy, z0],
                [0, 0, 1],
                R + gap,
                -R,
                z1 - z0 + R,
                material=material,
                gap=gap,
                name="side",
            ),
        ]
        self._start(sample, rock, far_field, local_damping, safety, law_options, comm)

    @property
    def side(self):
        return self.walls[2]

    def lengths(self):
        """Current (diameter, diameter, height) of the sample, m: the walls' less their activation
        gaps."""
        D = 2.0 * (self.side.radius - self.gap)
        return np.array([D, D, self.walls[1].point[2] - self.walls[0].point[2] - 2 * self.gap])

    def areas(self):
        D, _, H = self.lengths()
        return np.array([np.pi * D * H, np.pi * D * H, 0.25 * np.pi * D * D])

    def stresses(self):
        """(radial, radial, axial) stress, Pa: the side's normal forces over its contact
        area, the platens' mean over the cross-section."""
        A = self.areas()
        sr = self.side.normal_force / A[0]
        return np.array(
            [sr, sr, 0.5 * (self.walls[0].normal_force + self.walls[1].normal_force) / A[2]]
        )

    def move(self, axes, rate):
        """Platens (axis 2) and the side (axis 0 or 1) move in at the strain rate ``rate``
        (1/s, of the current height or diameter)."""
        L = self.lengths()
        axes = set(axes)
        if 2 in axes:
            v = 0.5 * rate * L[2]
            self.walls[0].velocity = np.array([0.0, 0.0, v])
            self.walls[1].velocity = np.array([0.0, 0.0, -v])
        if axes & {0, 1}:
            self.side.radial_velocity = -0.5 * rate * L[0]

    def servo(self, axes, target, vmax):
        """Servo control to ``target`` (Pa) of the platens (axis 2) and the side (axis 0 or 1);
        speed at most vmax (m/s)."""
        axes = set(axes)
        radius = Length.radius(self.side, -self.gap)
        servos = []
        if 2 in axes:
            servos += [
                Servo(w, target, area=Area(np.pi, radius, radius), relax=0.05, vmax=vmax)
                for w in self.walls[:2]
            ]
        if axes & {0, 1}:
            height = Length.gap(self.walls[0], self.walls[1], 2, -2 * self.gap)
            servos.append(
                Servo(
                    self.side, target, area=Area(2.0 * np.pi, radius, height), relax=0.05, vmax=vmax
                )
            )
        self.sim.servos = servos


def isotropic(cell, pressure0, strain, rate, record_every=200, callback=None):
    """Consolidate to ``pressure0`` (Pa), then compress all axes at the strain rate ``rate``
    (1/s) to the volumetric strain ``strain``. Returns a dict of arrays: eps_v, p (Pa),
    broken (bonds), time (s)."""
    cell.consolidate(pressure0)
    cell.set_reference()
    rows = []

    def advance(k):
        cell.move(range(3), rate)
        cell.sim.step(record_every)
        return 1

    def record(k):
        ev = 1.0 - cell.volume_ratio()
        row = (ev, float(np.mean(cell.stresses())), cell.broken(), cell.sim.time)
        rows.append(row)
        if callback:
            callback(row)
        return ev >= strain

    run_records(advance, record)
    a = np.array(rows)
    return {"eps_v": a[:, 0], "p": a[:, 1], "broken": a[:, 2], "time": a[:, 3]}


def triaxial(
    cell, confinement, strain, rate, record_every=200, callback=None, state=None, checkpoint=None
):
    """Consolidate to ``confinement`` (Pa), then shorten z at the strain rate ``rate`` (1/s)
    to the axial strain ``strain`` with the x and y walls under servo control at the
    confinement. Returns a dict of arrays: eps_a, q = sigma_z - (sigma_x + sigma_y)/2 (Pa),
    eps_v, broken, time; and "coordination", the cell's coordination numbers once consolidated.

    Resumable: ``checkpoint(state)``, when given, is called after each recorded row with the
    test's whole state (a dict holding the cell and the rows so far; picklable), and
    ``state`` — such a dict, loaded back — continues the test where it was saved. When the
    network outgrows the fixed step (StepOutgrownError), ``checkpoint`` is called with the
    state marked "outgrown" (the caller saves it and stops; the error is raised again if it
    returns), and a state so marked resumes with the step re-derived (safety x the new bound)."""
    if state is not None and state.pop("outgrown", None):
        state["cell"].sim.set_dt(None)
    if state is None:
        cell.consolidate(confinement)
        cell.set_reference()
        state = {"cell": cell, "rows": [], "coordination": cell.coordination()}
        cell.servo((0, 1), confinement, 10.0 * rate * float(cell.lengths().max()))
    cell, rows = state["cell"], state["rows"]

    def advance(k):
        cell.move((2,), rate)
        try:
            cell.sim.step(record_every)
        except StepOutgrownError as e:
            if checkpoint:
                state["outgrown"] = str(e)
                checkpoint(state)
            raise
        return 1

    def record(k):
        s, e = cell.stresses(), cell.strains()
        ev = 1.0 - cell.volume_ratio()
        row = (e[2], s[2] - 0.5 * (s[0] + s[1]), ev, cell.broken(), cell.sim.time)
        rows.append(row)
        if callback:
            callback(row)
        if checkpoint:  # (after every row, the last too: the case keeps what it saves)
            checkpoint(state)
        return rows[-1][0] >= strain

    if not rows or rows[-1][0] < strain:
        run_records(advance, record)
    a = np.array(rows)
    return {
        "eps_a": a[:, 0],
        "q": a[:, 1],
        "eps_v": a[:, 2],
        "broken": a[:, 3],
        "time": a[:, 4],
        "coordination": state.get("coordination"),
    }


def softening_index(q):
    """(peak - final) / peak of a deviatoric stress curve: > 0 softening, ~0 or below hardening."""
    q = np.asarray(q, float)
    peak = float(q.max())
    return (peak - float(q[-1])) / peak if peak > 0 else 0.0


def roughness(eps, q, spacing=1e-3):
    """How jagged a stress-strain curve is: the RMS second difference of ``q`` resampled at
    strain ``spacing``, over the peak |q| (0 for a straight or smoothly curved line sampled
    finely; a curve that jumps by a fraction f of its peak between samples scores about f)."""
    eps, q = np.asarray(eps, float), np.asarray(q, float)
    grid = np.arange(eps[0], eps[-1], spacing)
    if grid.size < 3:
        return 0.0
    qq = np.interp(grid, eps, q)
    return float(np.sqrt(np.mean(np.diff(qq, 2) ** 2)) / np.abs(q).max())
