"""The pile problem's scene: every parameter of a pile test with its unit and range
(``PileScene``), the smoke and the paper scenes, and what is derived from the parameters
alone (lengths, grain counts, the run's cost, the inertial number)."""

import hashlib
import json
import math
from dataclasses import asdict, dataclass, fields

import numpy as np

from ..dem.softrock import SoftRock
from ..errors import InputError
from ..io.arguments import fits_in_memory
from .element_tests import GRAIN_BYTES, grain_count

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

    diameter: float = 1e-3  # m, the pile D
    apex_angle: float = 60.0  # degrees, full cone angle
    sector: float = 90.0  # degrees: 90, 180 or 360
    scale: float = 2.0  # particle upscaling S
    dem_radius: float = 2.0  # D, the DEM zone's radius (shell included)
    dem_depth: float = 3.5  # D, the DEM zone's depth below the surface (shell included)
    # D, radius of the box sample the zone is carved from (0: the zone's own)
    sample_radius: float = 0.0
    sample_depth: float = 0.0  # D, depth of that box sample (0: the zone's own)
    shell: float = 1.5  # d50 S, overlap shell thickness
    chamber_radius: float = 15.0  # D
    chamber_height: float = 15.0  # D
    p0: float = 1e5  # Pa, in-situ (consolidation) stress
    depth: float = 1.0  # D, final depth of the cone shoulder below the surface
    velocity: float = 0.5  # m/s, jacking rate
    ramp: float = 0.05  # D of travel over which the pile speeds up from rest
    pile_E: float = 2.5e9  # Pa, pile-grain contact modulus
    pile_mu: float = 0.2
    local_damping: float = 0.7  # the DEM's (PFC local damping)
    porosity: float = 0.52
    seed: int = 0
    mesh_size: float = 1.0  # continuum element size at the shell, in shell thicknesses
    safety: float = 0.7  # DEM step as a fraction of the stable one (the pile contact adds ~15 %)
    # the stable step: Gershgorin's bound, or the network's largest
    # eigenvalue ("eigen": 1.9x the step on the default rock, stable, but the
    # smoke pile's mean force came 10 % lower at it: docs/performance.md)
    step_bound: str = "gershgorin"
    # DEM steps per continuum step (0: the largest the continuum allows; 1 with bridging)
    n_sub: int = 0
    # layer handshake: the shell springs' frequency capped at this multiple of the far
    # field's own by raising the lumped mass of the light nodes under the shell
    # (Coupling mass_scaling; 0: none). 1.5: the default FDM pile takes 7 DEM steps a grid
    # step instead of 3, the FEM 7 instead of 5; on the smoke pile the mean force moved by
    # -0.41 % (FDM) and +0.16 % (FEM) beside a roundoff spread of 0.45 % (docs/coupling.md)
    mass_scaling: float = 1.5
    # d50 S, the cube of the small-strain tests that give the far field's E, nu
    elastic_edge: float = 10.0
    elastic_axes: int = 3  # how many axes (z, x, y) those tests are run along and averaged
    # Pa, the far field's E if given (0: measured on the rock, Calibration.elastic)
    far_E: float = 0.0
    far_nu: float = 0.0  # the far field's nu when far_E is given
    surcharge: float = 0.0  # Pa, dead load on the DEM zone's top surface (0: free surface)
    outer: str = "fixed"  # chamber's outer boundary: "fixed" or "stress" (radial stress kept at p0)
    # a graded zone (femdem.dem.grading.RadialGrade): grains at S within grade_fine D of the
    # axis, grade_ratio times larger beyond a transition of grade_ramp coarse d50; ratio 1:
    # uniform
    grade_ratio: float = 1.0
    grade_fine: float = 1.5  # D
    grade_ramp: float = 2.0  # d50 S grade_ratio (coarse grains)

    # each field's allowed range, checked when the scene is made (lo, hi, whether lo is open);
    # the relations between fields are check()'s
    RANGES = {
        "diameter": (0, 1.0, True),
        "apex_angle": (0, 180.0, True),
        "sector": (0, 360.0, True),
        "scale": (0, 100.0, True),
        "dem_radius": (0, 1e3, True),
        "dem_depth": (0, 1e3, True),
        "sample_radius": (0, 1e3, False),
        "sample_depth": (0, 1e3, False),
        "shell": (0, 100.0, True),
        "chamber_radius": (0, 1e4, True),
        "chamber_height": (0, 1e4, True),
        "p0": (0, 1e9, True),
        "depth": (0, 1e3, True),
        "velocity": (0, 1e3, True),
        "ramp": (0, 1e3, False),
        "pile_E": (0, 1e13, True),
        "pile_mu": (0, 10.0, False),
        "local_damping": (0, 0.99, False),
        "porosity": (0, 1.0, True),
        "seed": (0, 2**63 - 1, False),
        "mesh_size": (0, 100.0, True),
        "safety": (0, 1.0, True),
        "n_sub": (0, 10**6, False),
        "mass_scaling": (0, 100.0, False),
        "elastic_edge": (4, 100.0, False),
        "elastic_axes": (1, 3, False),
        "far_E": (0, 1e13, False),
        "far_nu": (-1, 0.5, True),
        "surcharge": (0, 1e9, False),
        "grade_ratio": (1.0, 8.0, False),
        "grade_fine": (0, 1e3, False),
        "grade_ramp": (0, 100.0, False),
    }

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
                raise InputError(
                    f"pile: '{f.name}' must be a finite number in {'(' if lo_open else '['}{lo:g}, "
                    f"{hi:g}], got {v!r}."
                )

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

    @property
    def graded(self):
        return self.grade_ratio != 1.0

    def grade(self, centre=(0.0, 0.0)):
        """The zone's RadialGrade about the pile axis at ``centre`` (x, y in m, in the frame
        of the sample it is applied to), or None for a uniform zone."""
        if not self.graded:
            return None
        from ..dem.grading import RadialGrade

        return RadialGrade(
            float(self.grade_ratio),
            self.grade_fine * self.diameter,
            self.grade_ramp * self.d50 * self.grade_ratio,
            tuple(float(c) for c in centre),
        )

    def grade_summary(self):
        """The grade as a summary reports it (empty for a uniform zone)."""
        if not self.graded:
            return {}
        return {
            "S_min": self.scale,
            "S_max": self.scale * self.grade_ratio,
            "r_fine_D": self.grade_fine,
            "ramp_d50_coarse": self.grade_ramp,
        }

    def lengths(self):
        """(R_dem, H_dem, t, R_chamber, H_chamber) in m; the shell is ``shell`` of the grains
        at the zone's edge (the coarse ones of a graded zone) thick."""
        D = self.diameter
        return (
            self.dem_radius * D,
            self.dem_depth * D,
            self.shell * self.d50 * self.grade_ratio,
            self.chamber_radius * D,
            self.chamber_height * D,
        )

    def cone_height(self):
        return 0.5 * self.diameter / math.tan(math.radians(0.5 * self.apex_angle))

    # what the run-time estimate stands on, measured on the default scene (docs/performance.md):
    # its DEM step at S = 1 (the step grows as S: masses as S^3, stiffnesses as S), and the
    # coupled pile's particle-steps per second on the project's 2-core machine
    DT_AT_S1 = 6.2e-9  # s
    PARTICLE_STEPS_PER_S = 2.0e6

    def estimate(self, all_dem=False):
        """What the run will cost before anything is built: {"grains": the DEM zone's (or with
        ``all_dem`` the chamber's) estimated grain count, "steps": DEM steps to the final depth,
        "hours": wall time at PARTICLE_STEPS_PER_S, "bytes": memory at GRAIN_BYTES a grain}."""
        R, H, _, Rc, Hc = self.lengths()
        r, h = (Rc, Hc) if all_dem else (R, H)
        if self.graded:  # the volume at S, each part weighted by its grains' g^-3
            rho = np.linspace(0.0, r, 4001)
            g = self.grade().factor(np.c_[rho, np.zeros((rho.size, 2))])
            area = float(np.trapezoid(2.0 * math.pi * rho * g**-3, rho))
            grains = grain_count(self.rock, self.fraction * area * h, self.porosity)
        else:
            grains = grain_count(self.rock, self.fraction * math.pi * r * r * h, self.porosity)
        travel = 0.02 * self.diameter + self.cone_height() + self.depth * self.diameter
        steps = travel / (self.velocity * self.DT_AT_S1 * self.scale)
        return {
            "grains": grains,
            "steps": steps,
            "hours": grains * steps / self.PARTICLE_STEPS_PER_S / 3600.0,
            "bytes": grains * GRAIN_BYTES,
        }

    def inertial_number(self, p):
        """I = (v / D) d50 S / sqrt(p / rho_s) at the mean stress p (Pa)."""
        return self.velocity / self.diameter * self.d50 / math.sqrt(p / self.rock.density)

    def check(self, all_dem=False):
        """Refuse bad input before any long work (InputError names the parameter)."""
        if self.step_bound not in ("eigen", "gershgorin"):
            raise InputError(
                f"pile: 'step_bound' must be 'eigen' or 'gershgorin', got {self.step_bound!r}."
            )
        if self.sector not in SECTORS:
            raise InputError(f"pile: 'sector' must be 90, 180 or 360 degrees, got {self.sector:g}.")
        if 0.0 < self.mass_scaling < MASS_SCALING_MIN:
            raise InputError(
                f"pile: 'mass_scaling' (--mass-scaling) must be 0 (none) or at least "
                f"{MASS_SCALING_MIN:g}, got {self.mass_scaling:g}: a lower cap adds many times "
                "the shell nodes' own mass (0.5 added 3.8x on the default FDM pile)."
            )
        if not (
            self.velocity > 0
            and self.depth > 0
            and math.isfinite(self.velocity)
            and math.isfinite(self.depth)
        ):
            raise InputError(
                "pile: 'velocity' (--rate, m/s) and 'depth' (--depth, D) must be finite and > 0, "
                "got "
                f"{self.velocity:g} and {self.depth:g}."
            )
        if not (self.p0 > 0 and math.isfinite(self.p0)):
            raise InputError(
                "pile: 'p0' (--p0, the in-situ stress) must be a finite number of Pa > 0, got "
                f"{self.p0:g}; "
                "e.g. 1e5."
            )
        D, d = self.diameter, self.d50
        R, H, t, Rc, Hc = self.lengths()
        if R < 0.5 * D + 3 * d:
            raise InputError(
                f"pile: 'dem_radius' {self.dem_radius:g} D ({R * 1e3:.3g} mm) is under D/2 + 3 "
                "grains "
                f"({(0.5 * D + 3 * d) * 1e3:.3g} mm at d50 S = {d * 1e6:.0f} um); widen it or "
                "lower S."
            )
        if t <= 0 or R - t < 0.5 * D + 2 * d:
            raise InputError(
                f"pile: the shell ({self.shell:g} grains) leaves no free rock round the pile; "
                "thin the shell or widen 'dem_radius'."
            )
        tip_final = self.depth * D + self.cone_height()
        if H - t < tip_final + 2 * d:
            raise InputError(
                f"pile: 'dem_depth' {self.dem_depth:g} D puts the shell within 2 grains of the "
                "final tip "
                f"({tip_final / D:.2f} D deep); deepen it to at least "
                f"{(tip_final + 2 * d + t) / D:.2f} D."
            )
        for name, zone in (("sample_radius", "dem_radius"), ("sample_depth", "dem_depth")):
            if getattr(self, name) and getattr(self, name) < getattr(self, zone):
                raise InputError(
                    f"pile: '{name}' {getattr(self, name):g} D must be 0 (the zone's own) or at "
                    "least "
                    f"'{zone}' {getattr(self, zone):g} D: the zone is carved from that sample."
                )
        if self.graded:
            g = self.grade()
            end = g.r_fine + g.ramp
            if g.r_fine < 0.5 * D + 2 * d:
                raise InputError(
                    f"pile: the grade's fine core 'grade_fine' {self.grade_fine:g} D must hold the "
                    f"pile and two fine grains: give at least {(0.5 * D + 2 * d) / D:.2f} D."
                )
            if end > R - t:
                raise InputError(
                    f"pile: the grade's transition ends at {end / D:.2f} D ('grade_fine' "
                    f"{self.grade_fine:g} D and {self.grade_ramp:g} coarse d50), past the start of "
                    f"the shell at {(R - t) / D:.2f} D; lower 'grade_fine' or widen 'dem_radius'."
                )
        if not all_dem and (Rc <= R + t or Hc <= H + t):
            raise InputError(
                f"pile: the chamber ({self.chamber_radius:g} x {self.chamber_height:g} D) must be "
                "larger "
                f"than the DEM zone plus a shell ({(R + t) / D:.2f} x {(H + t) / D:.2f} D)."
            )
        I0 = self.inertial_number(self.p0)
        if I0 > 0.1:
            raise InputError(
                f"pile: the rate {self.velocity:g} m/s gives an inertial number {I0:.3g} at p0 "
                f"(above 0.1: not quasi-static); lower 'velocity' below "
                f"{0.1 * self.velocity / I0:.3g} m/s."
            )
        if not self.surcharge >= 0:
            raise InputError(
                f"pile: 'surcharge' must be >= 0 Pa (0: a free surface), got {self.surcharge:g}."
            )
        if self.elastic_axes not in (1, 2, 3) or self.elastic_edge < 4:
            raise InputError(
                f"pile: 'elastic_axes' must be 1, 2 or 3 and 'elastic_edge' at least 4 grains, got "
                f"{self.elastic_axes} and {self.elastic_edge:g}."
            )
        if not (self.far_E == 0 or 1e6 <= self.far_E <= 1e12) or not -1.0 < self.far_nu < 0.5:
            raise InputError(
                "pile: 'far_E' must be 0 (measured on the rock) or in [1e6, 1e12] Pa and 'far_nu' "
                "in "
                f"(-1, 0.5), got {self.far_E:g} and {self.far_nu:g}."
            )
        cost = self.estimate(all_dem)
        fits, memory = fits_in_memory(cost["grains"], GRAIN_BYTES)
        if not fits:
            raise InputError(
                f"pile: the {'chamber' if all_dem else 'DEM zone'} would hold about "
                f"{cost['grains']:.3g} "
                f"grains, {cost['bytes'] / 2**30:.3g} GiB, over half of this machine's "
                f"{memory / 2**30:.3g} GiB; give a larger 'scale', a narrower 'dem_radius' or "
                f"'dem_depth', or a 'sector' of 90."
            )
        if self.outer not in ("fixed", "stress"):
            raise InputError(
                "pile: 'outer' must be 'fixed' (radially fixed) or 'stress' (constant radial "
                "stress "
                f"p0), got {self.outer!r}."
            )

    def key(self, *names):
        d = asdict(self)
        return hashlib.sha1(
            json.dumps({k: d[k] for k in names}, sort_keys=True).encode()
        ).hexdigest()[:12]


# the smoke pile: the smallest scene that still jacks a pile into bonded rock (231 grains at
# S = 2.5, under a minute of jacking), the one the cases' --smoke and the tests run
SMOKE = dict(
    scale=2.5,
    dem_radius=1.6,
    dem_depth=2.5,
    chamber_radius=5.0,
    chamber_height=6.0,
    depth=0.15,
    velocity=1.5,
    elastic_edge=7.0,
    elastic_axes=1,
)
# the smoke pile with a grade (cases/pile.py --smoke --grade 2:4): a zone wide enough for a fine
# core that holds the pile and two fine grains, the transition and the coarse shell
SMOKE_GRADED = dict(dem_radius=2.4, grade_fine=1.0, grade_ramp=1.0)
# the paper's scene (docs/pile.md): the experiment's grain scale S = 1 (D / d50 about 8.6), a
# quarter of a 3 D x 8 D DEM zone in a 15 D x 20 D chamber, the shoulder jacked to 5 D at
# 1 m/s (an inertial number about 1e-3 at S = 1); about 4.3e4 grains and 9.4e5 DEM steps
PAPER = dict(
    scale=1.0,
    sector=90.0,
    dem_radius=3.0,
    dem_depth=8.0,
    chamber_radius=15.0,
    chamber_height=20.0,
    depth=5.0,
    velocity=1.0,
    # the study's runs began without it (their checkpoints resume as they ran)
    mass_scaling=0.0,
)
# the lowest shell-frequency cap a pile takes (below it the selective mass scaling adds
# several times the loaded nodes' own mass)
MASS_SCALING_MIN = 0.25
# fields added after runs were checkpointed, each with the value that keeps such a run as it
# was: a checkpoint that does not name one resumes at that value (pile.same_scene)
ADDED_FIELDS = {"mass_scaling": 0.0}
# where the tip resistance counts as steady in a deep run (D below the surface)
STEADY_D = (3.0, 5.0)


def mean_over_depth(z, F, lo, hi):
    """The mean of a history column ``F`` over shoulder depths lo..hi (D; ``z`` the rows'
    depths), from the history interpolated on a uniform depth grid."""
    return float(np.mean(np.interp(np.linspace(lo, hi, 201), z, F)))
