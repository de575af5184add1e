"""The DEM driver: owns the contact state, rebuilds neighbours, steps, keeps the energy ledger."""

import functools
import math
import os
import time
from dataclasses import dataclass

import numba
import numpy as np

from ..errors import (
    InputError,
    InstabilityError,
    StepOutgrownError,
    check_known,
    finite_array,
    positive,
)
from ..numba_setup import configure, ensure_configured
from ..timing import Timer
from . import eigen_step as EIG
from . import kernels as K
from . import ramped
from . import stepper as ST
from .domain import SerialDomain
from .fixes import Fix
from .neighbours import build_list, cell_order, transfer_history
from .particles import SPIN_LOCKED, Particles
from .servo import Servo
from .walls import N_GEOM, N_REACT, PREV, Cylinder, Plane, Wall

_DEFAULTS = {
    "gravity": (0.0, 0.0, 0.0),  # m/s^2
    "dt": None,  # s; None: safety * stable step; "auto": that, re-derived at every list rebuild
    "safety": 0.8,  # fraction of the stable step used when dt is None
    "local_damping": 0.0,  # PFC local damping coefficient alpha (0..1)
    "viscous_damping": 0.0,  # mass-proportional damping rate, 1/s
    "skin": None,  # m; None: 0.2 * mean diameter
    "reorder_every": 20,  # reorder particles by cell every this many list rebuilds
    "allow_unstable_dt": False,  # accept dt above the stable step (then watch for blow-up)
    "initial_wall_overlap": 0.05,  # largest initial particle-wall overlap, fraction of the radius
    "blowup_factor": 0.5,  # energy created beyond this fraction of the energy scale is a blow-up
    "threads": None,  # Numba threads (None: all)
    # threaded kernels (None: from the law's parallel_min particles on, if threads > 1)
    "parallel": None,
    "timer": None,  # a femdem.timing.Timer to book into (shared with a coupling); None: its own
    # the stable step's bound on the network's largest eigenvalue: "gershgorin" (row sums:
    # guaranteed, and well below the limit) or "eigen" (power iteration on the same network,
    # +10 %: femdem.dem.eigen_step)
    "step_bound": "gershgorin",
    # a fixed dt above a new stable step: "raise" StepOutgrownError at that rebuild, or "flag" it in
    # sim.outgrown and go on (for a driver that stops at a consistent point: a coupled step's end)
    "on_outgrown": "raise",
}

# steps between re-cuts of the threaded pair kernel's chunks to the contacts of the moment
# (they form and open between list rebuilds, so chunks cut at the last rebuild drift out of
# balance; a cut costs a few ns a listed pair: docs/performance.md, the design measurements)
RECHUNK_STEPS = 100


@dataclass
class CompiledCall:
    """One call of the compiled stepping as ``Simulation.compiled_call`` sets it up:
    ``fn(nsteps, *args)``; the wall rows ``g``, velocities ``wv``, scalars ``scal`` and
    ``clock`` among ``args`` (what the call changes in place); its stats and a copy of them
    from before it; and ``rechunk``, the steps after which a threaded scene's chunks are cut
    again (-1: never)."""

    fn: object
    nsteps: int
    args: tuple
    g: np.ndarray
    wv: np.ndarray
    scal: np.ndarray
    clock: np.ndarray
    stats: np.ndarray
    stats_before: np.ndarray
    rechunk: int


# where _step_scalars puts its values, in its order
_SCALAR_SLOTS = np.array(
    [
        ST.S_DT,
        ST.S_ALPHA,
        ST.S_VISC,
        ST.S_REACH,
        ST.S_REBUILD2,
        ST.S_BLOWUP,
        ST.S_NOISE,
        ST.S_DRIVEN,
        ST.S_LOCK,
        ST.S_WALL_TRAVEL,
        ST.S_FEXT,
    ]
)
# the servo arrays of a scene without servos (read-only in the stepping)
_NO_SERVOS = (np.zeros((0, ST.N_SERVO_I), np.int64), np.zeros((0, ST.N_SERVO_F)))
# the pair kernels' length scales of an ungraded sample (Simulation.pair_scales)
_UNGRADED = np.zeros(0)
# a threaded scene whose arrays (``state_bytes``) exceed this many last-level caches gives its
# pair, wall and integration kernels one set of chunks, so a grain stays on one thread through
# the step; a smaller one balances each kernel on its own (``kernels.step_chunks``). The box
# deck's lattice on two threads (16 MB cache): each kernel its own chunks 3-7 % faster at 4,096
# to 28,672 grains (2.3-16.4 MiB), mixed at 34,680 (19.9 MiB), the shared ones faster at 46,208
# (26.5 MiB: 1.12x)
SHARED_CHUNKS_CACHES = 1.2


@functools.cache
def last_level_cache_bytes():
    """The size of this machine's largest CPU cache (bytes, from Linux's sysfs; 32 MiB where
    it cannot be read)."""
    root = "/sys/devices/system/cpu/cpu0/cache"
    try:
        entries = [e for e in os.listdir(root) if e.startswith("index")]
    except OSError:
        entries = []
    sizes = []
    for entry in entries:
        try:
            with open(os.path.join(root, entry, "size")) as fh:
                text = fh.read().strip().upper()
            sizes.append(
                int(text.rstrip("KMG"))
                * {"K": 1 << 10, "M": 1 << 20, "G": 1 << 30}.get(text[-1:], 1)
            )
        except (OSError, ValueError):
            continue
    return max(sizes) if sizes else 32 << 20


class Simulation:
    """A DEM scene: particles, one contact law, walls, gravity, damping, time stepping.

    Time is in s, energies in J. After each step, walls carry their reactions, particles
    their forces, torques and contact counts, and ``energy_balance()`` the ledger.

    Parameters
    ----------
    particles : femdem.dem.Particles
        The grains (positions m, radii m, masses kg, ...).
    law : femdem.dem.laws.ContactLaw
        The contact law: ``LinearLaw``, ``HertzMindlinLaw`` or the soft rock's ``BondDamageLaw``.
    walls : sequence of femdem.dem.Wall, optional
        ``Plane``, ``Cylinder`` or ``Revolution`` walls.
    servos : sequence of femdem.dem.Servo, optional
        Servos that move walls to hold a stress (fixes; ``sim.servos`` lists them).
    fixes : sequence of femdem.dem.fixes.Fix, optional
        Other fixes: dead loads (``femdem.dem.DeadLoad``) or a kind of your own
        (``femdem.dem.fixes``: one class, three hooks).
    gravity : 3 floats, optional
        m/s^2 (default none).
    dt : float, None or "auto", optional
        The step, s; None (default): ``safety`` times the stable step; "auto": that, derived
        again at every list rebuild.
    safety : float, optional
        Fraction of the stable step taken when ``dt`` is None or "auto" (default 0.8).
    local_damping : float, optional
        PFC's local damping coefficient alpha, 0 <= alpha < 1 (default 0; 0.7 for statics).
    viscous_damping : float, optional
        Mass-proportional damping rate, 1/s (default 0).
    skin : float, optional
        Neighbour-list skin, m (default 0.2 mean diameters).
    step_bound : "gershgorin" or "eigen", optional
        The bound on the network's largest eigenvalue behind the stable step (docs/dem.md).
    threads, parallel, timer, reorder_every, allow_unstable_dt, initial_wall_overlap,
    blowup_factor, on_outgrown : optional
        The rest of ``Simulation.defaults()``, each explained there. Unknown names are refused
        with a suggestion.
    """

    @staticmethod
    def defaults():
        return dict(_DEFAULTS)

    def __init__(self, particles, law, walls=(), servos=(), fixes=(), **options):
        check_known("Simulation", options.keys(), _DEFAULTS.keys())
        opt = {**_DEFAULTS, **options}
        if not isinstance(particles, Particles):
            raise InputError("Simulation: 'particles' must be a femdem.dem.Particles.")
        self.p = particles
        self.law = law
        self.walls = list(walls)
        for wall in self.walls:
            if not isinstance(wall, Wall):
                raise InputError(
                    f"Simulation: walls must be femdem.dem walls (Plane, Cylinder, Revolution), "
                    f"got {type(wall).__name__}."
                )
        self.fixes = []
        self.servos = servos
        for fix in fixes:
            self.add_fix(fix)
        self.gravity = finite_array(
            "Simulation", "gravity", np.asarray(opt["gravity"], float).reshape(1, 3), (3,)
        )[0]
        self.safety = positive("Simulation", "safety", opt["safety"])
        self.alpha = positive("Simulation", "local_damping", opt["local_damping"], allow_zero=True)
        if self.alpha >= 1.0:
            raise InputError(
                "Simulation: 'local_damping' must be below 1 (PFC uses 0.7 for statics)."
            )
        self.visc = positive(
            "Simulation", "viscous_damping", opt["viscous_damping"], allow_zero=True
        )
        self.allow_unstable = bool(opt["allow_unstable_dt"])
        self.blowup_factor = positive("Simulation", "blowup_factor", opt["blowup_factor"])
        self.reorder_every = int(opt["reorder_every"])
        if opt["on_outgrown"] not in ("raise", "flag"):
            raise InputError(
                f"Simulation: 'on_outgrown' must be 'raise' or 'flag', got {opt['on_outgrown']!r}."
            )
        self.on_outgrown = opt["on_outgrown"]
        if opt["step_bound"] not in ("gershgorin", "eigen"):
            raise InputError(
                "Simulation: 'step_bound' must be 'gershgorin' or 'eigen', got "
                f"{opt['step_bound']!r}."
            )
        self.step_bound = opt["step_bound"]
        self.outgrown = None  # with on_outgrown="flag": why the fixed step no longer holds (str)
        ensure_configured()  # femdem.configure()'s defaults unless the script called it (the
        # reordering at the first list build runs a parallel kernel before the neighbour search)
        if opt["threads"] is not None:  # process-wide, as femdem.configure(threads=...)
            configure(threads=opt["threads"], threading_layer=None)
        d_mean = 2.0 * float(np.mean(self.p.r))
        self.skin = (
            positive("Simulation", "skin", opt["skin"]) if opt["skin"] is not None else 0.2 * d_mean
        )
        # a graded sample's pair lengths grow with its grains' scales (laws.reads_length_scale)
        own = self.p.length_scale[: self.domain.owned_rows()]
        off = self.domain.max(float(np.max(np.abs(own - 1.0), initial=0.0)))
        if off > 0.0 and not law.reads_length_scale:
            raise InputError(
                f"Simulation: the {law.name} law does not read the grains' length scales; give "
                "Particles(length_scales=1) or a law that does (BondDamageLaw)."
            )
        self.reach = float(law.interaction_range) * self.domain.max(float(np.max(own, initial=0.0)))
        self.wall_tol = positive(
            "Simulation", "initial_wall_overlap", opt["initial_wall_overlap"], allow_zero=True
        )
        self.check_walls(self.walls, self.wall_tol)

        n, nh = self.p.n, law.n_history
        self.flip = np.asarray(law.history_flip, dtype=np.float64)
        self.whist = np.zeros((len(self.walls), n, nh))
        self.row_start = np.zeros(n + 1, np.int64)
        self.nbr = np.zeros(0, np.int32)
        self.hist = np.zeros((0, nh))
        self.touch = np.zeros(0, np.uint8)
        self.time = 0.0
        self.steps = 0
        self.rebuilds = 0
        self.timers = opt["timer"] if opt["timer"] is not None else Timer()
        self._timed_from = 0
        # the threads and the cache the chunks are cut for
        # (kept, so a resumed run cuts the same chunks)
        self.nthreads = numba.get_num_threads()
        self.cache_bytes = last_level_cache_bytes()
        self.parallel, self.nchunks = self._threading(self.nthreads, opt["parallel"])
        self._stats = np.zeros(ST.N_STATS)
        self.active_pairs = 0
        # per-particle wall force, torque and contact count of the step (scratch)
        self._fw, self._tw, self._ncw = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n, np.int64)
        self._wall_arrays()
        # what the law keeps beside the pair history (a bonded law: its bonds and their events)
        self.law_state = law.attach(self)
        # objects keeping per-grain values of their own (a coupling's shell): ``fields()`` gives
        # them over the owned rows, ``take(fields)`` gets them back after the rows were
        # reordered or the grains moved between ranks (not pickled: their owners attach again)
        self.carriers = []
        self._lock_extra = 0.0
        self.unconverged_returns = 0
        self._pair_out = np.zeros((self.nchunks, K.N_OUT))
        self.rebuild_list(reorder=True)
        self.dt_stable = self.stable_dt()
        self.dt = None
        self.auto_dt = False
        self.dt_changes = 0
        self.set_dt(opt["dt"])
        self.reset_ledger()

    # ------------------------------------------------------------------ set-up checks
    def _wall_arrays(self):
        law, nw = self.law, len(self.walls)
        self.wparams = (
            np.array([law.wall_params(wl.material) for wl in self.walls]).reshape(nw, -1)
            if nw
            else np.zeros((0, law.params.size))
        )
        self.wkind = np.array([wl.kind for wl in self.walls], dtype=np.int64)
        self._int_out = np.zeros((self.nchunks, nw * N_REACT + K.N_E))
        self._react = np.zeros((nw, N_REACT))

    def check_walls(self, walls, tol, when="at the start"):
        x, r = self.p.x, self.p.r
        for wl in walls:
            over = wl.overlap_check(x, r)
            bad = np.flatnonzero(over > r * tol)
            if bad.size:
                k = bad[np.argmax(over[bad])]
                raise InputError(
                    f"Simulation: particle {k} (radius {r[k]:.4g} m) overlaps wall '{wl.name}' by "
                    f"{over[k]:.4g} m{' (its activation gap counted)' if wl.gap else ''} {when} "
                    f"({bad.size} particles overlap more than "
                    f"initial_wall_overlap={tol} of their radius). Move the wall or the particles "
                    "apart."
                )
        planes = [wl for wl in self.walls if isinstance(wl, Plane)]
        for a in range(len(planes)):
            for b in range(a + 1, len(planes)):
                pa, pb = planes[a], planes[b]
                if np.dot(pa.normal, pb.normal) < -0.999999:
                    gap = float(np.dot(pb.point - pa.point, pa.normal))
                    if gap < 2.0 * r.min():
                        raise InputError(
                            f"Simulation: walls '{pa.name}' and '{pb.name}' face each other "
                            f"{gap:.4g} m apart, "
                            f"less than the smallest particle diameter {2 * r.min():.4g} m: they "
                            "overlap. Move them apart."
                        )

    def add_wall(self, wall, tol=0.0):
        """Put ``wall`` into the running scene (e.g. a pile after consolidation). Refused, with
        the number of particles it cuts and the deepest overlap, when it overlaps particles by
        more than ``tol`` of their radius. The stable step is re-derived; a ``dt`` above it is
        refused as in set_dt."""
        if not isinstance(wall, Wall):
            raise InputError(
                f"Simulation.add_wall: expected a femdem.dem wall, got {type(wall).__name__}."
            )
        if any(wl is wall for wl in self.walls):
            raise InputError(f"Simulation.add_wall: wall '{wall.name}' is already in the scene.")
        self.check_walls([wall], tol, when="where it is put in")
        self.walls.append(wall)
        self.whist = np.concatenate([self.whist, np.zeros((1,) + self.whist.shape[1:])])
        self._wall_arrays()
        self._wall_lists()
        self.dt_stable = self.stable_dt()
        self.set_dt("auto" if self.auto_dt else self.dt)

    def remove_wall(self, wall):
        """Take ``wall`` (and any servo on it) out of the scene. Its contacts' stored energy
        leaves with it, so the energy ledger restarts."""
        k = next((i for i, wl in enumerate(self.walls) if wl is wall), None)
        if k is None:
            raise InputError(
                f"Simulation.remove_wall: wall '{getattr(wall, 'name', wall)}' is not in the scene."
            )
        del self.walls[k]
        for fix in [f for f in self.fixes if any(w is wall for w in f.walls())]:
            self.remove_fix(fix)
        self.whist = np.ascontiguousarray(np.delete(self.whist, k, axis=0))
        self._wall_arrays()
        self._wall_lists()
        self.refresh_stable_step()
        self.reset_ledger()

    # ------------------------------------------------------------------ fixes
    def add_fix(self, fix):
        """Put ``fix`` (a femdem.dem.fixes.Fix: a servo, a dead load, ...) into the scene; its
        ``install`` hook checks that it fits and applies what it sets once."""
        if not isinstance(fix, Fix):
            raise InputError(
                "Simulation.add_fix: expected a femdem.dem.fixes.Fix (a Servo, a DeadLoad, ...), "
                "got "
                f"{type(fix).__name__}."
            )
        if any(f is fix for f in self.fixes):
            raise InputError(f"Simulation.add_fix: this {fix.name} is already in the scene.")
        fix.install(self)
        self.fixes.append(fix)

    def remove_fix(self, fix):
        """Take ``fix`` out of the scene; its ``uninstall`` hook undoes what it set."""
        k = next((i for i, f in enumerate(self.fixes) if f is fix), None)
        if k is None:
            raise InputError(
                f"Simulation.remove_fix: this {getattr(fix, 'name', fix)} is not in the scene."
            )
        fix.uninstall(self)
        del self.fixes[k]

    @property
    def servos(self):
        """The scene's servos (its fixes that are Servos); assigning a list puts those in the
        place of the servos there were."""
        return [f for f in self.fixes if isinstance(f, Servo)]

    @servos.setter
    def servos(self, servos):
        servos = list(servos)
        if any(not isinstance(s, Servo) for s in servos):
            raise InputError(
                "Simulation: each of 'servos' must be a femdem.dem.Servo (other fixes go in "
                "'fixes', or add_fix)."
            )
        for s in self.servos:
            self.remove_fix(s)
        for s in servos:
            self.add_fix(s)

    def set_dt(self, dt):
        """Set the time step (s). None: safety * stable step. "auto": the same, re-derived at
        every neighbour-list rebuild (and wall change) as PFC's automatic step does, so that a
        network that stiffens (grains falling into a packing, a sample under rising stress)
        never outruns it; a scene with no contact within reach starts from the step of one
        contact on its smallest grain. A number fixes the step: above the stable step it is
        refused unless the simulation was built with allow_unstable_dt=True."""
        self.auto_dt = isinstance(dt, str) and dt == "auto"
        self.outgrown = None
        if self.auto_dt:
            self._auto_step()
            return
        if isinstance(dt, str):
            raise InputError(f"Simulation: 'dt' must be a step in s, None or 'auto', got {dt!r}.")
        if dt is None:
            if not math.isfinite(self.dt_stable):
                raise InputError(
                    "Simulation: no contacts are within reach, so the stable step is unbounded; "
                    "give 'dt'."
                )
            self.dt = self.safety * self.dt_stable
            return
        dt = positive("Simulation", "dt", dt)
        if dt > self.dt_stable and not self.allow_unstable:
            raise InputError(
                f"Simulation: dt = {dt:.4g} s exceeds the stable step {self.dt_stable:.4g} s "
                f"(recommended {self.safety * self.dt_stable:.4g} s). Use a smaller 'dt', or pass "
                "allow_unstable_dt=True to override (a blow-up is then detected and stopped)."
            )
        self.dt = dt

    def refresh_stable_step(self):
        """Re-derive the stable step after the network or the walls changed (and, in automatic
        mode, the step with it)."""
        self.dt_stable = self.stable_dt()
        if self.auto_dt:
            self._auto_step()

    def _auto_step(self):
        """dt = safety * the stable step (automatic mode); the ledger's per-step works use
        each step's own dt, so it stays exact across the changes."""
        stable = self.dt_stable if math.isfinite(self.dt_stable) else self._lone_contact_dt()
        dt = self.safety * stable
        if dt != self.dt:
            self.dt_changes += self.dt is not None
            self.dt = dt

    def _lone_contact_dt(self):
        """Stable step of one touching pair of the scene's smallest grains (s): the step of a
        network with no contact yet."""
        k = int(np.argmin(self.p.r))
        r = float(self.p.r[k])
        x = np.array([[0.0, 0.0, 0.0], [2.0 * r, 0.0, 0.0]])
        rr = np.full(2, r)
        im = np.full(2, self.p.inv_mass()[k])
        ii = np.full(2, self.p.inv_inertia()[k])
        rows = K.stiffness_rows(
            self.law.pair_stiffness,
            self.law.params,
            self.wparams[:0],
            self.wkind[:0],
            np.zeros((0, N_GEOM)),
            np.zeros((0, 3)),
            x,
            rr,
            im,
            ii,
            np.ones(2),
            np.array([0, 1, 1], np.int64),
            np.array([1], np.int32),
            self.reach + self.skin,
            self.skin,
        )
        lam = float(rows.max()) * (1.0 + self.alpha)
        return 2.0 / math.sqrt(lam) if lam > 0 else math.inf

    # ------------------------------------------------------------------ neighbours
    def wall_geometry(self):
        """The walls as the compiled stepping reads them: (geometry rows (n_walls, N_GEOM),
        velocities (n_walls, 3), m/s)."""
        nw = len(self.walls)
        g = np.zeros((nw, N_GEOM))
        v = np.zeros((nw, 3))
        for k, wl in enumerate(self.walls):
            g[k] = wl.geometry()
            v[k] = wl.velocity
        return g, v

    def _wall_lists(self):
        """Each wall's contact list: the particles whose gap to it is under 1.5 skins (until
        the next list rebuild a particle moves at most one skin from here, counting what it
        moved since the last one, and a wall half a skin before its list is renewed). Only the
        particles this scene owns (``domain.owned_rows()``) are listed."""
        n = self.domain.owned_rows()
        x, r = self.p.x[:n], self.p.r[:n]
        rows = [np.flatnonzero(wl.near(x, r, 1.5 * self.skin)) for wl in self.walls]
        self._wall_start = np.zeros(len(rows) + 1, np.int64)
        self._wall_start[1:] = np.cumsum([q.size for q in rows])
        self._wall_rows = np.concatenate(rows).astype(np.int64) if rows else np.zeros(0, np.int64)
        self._wref = self.wall_geometry()[0]
        # the wall kernel writes only the listed rows: the others must hold no wall force
        self._fw[:] = 0.0
        self._tw[:] = 0.0
        self._ncw[:] = 0

    def _damped(self):
        """Whether the scene has local or viscous damping (without, the integration skips it)."""
        return self.alpha > 0.0 or self.visc > 0.0

    # ------------------------------------------------------------------ the scene over ranks
    @property
    def domain(self):
        """Where this scene's grains live (``femdem.dem.domain.SerialDomain``: one process holds
        them all): owned rows, sums over ranks, the halo's two directions. A
        ``DistributedSimulation`` hands out its ``SlabDomain``."""
        d = self.__dict__.get("_domain")
        if d is None:
            d = self._domain = self._domain_kind(self)
        return d

    _domain_kind = SerialDomain

    def _spins_changed(self):
        """After spins were locked here: ghosts take their owners' new spins and flags."""

    def stiffness_rows(self, inv_m, inv_i):
        """Per owned grain, the Gershgorin row sum (1/s^2) of the contact network with these
        inverse masses and inertias (per row, owned then ghosts): pairs within reach of
        touching, walls within the skin; each grain's pairs completed over the ranks."""
        g, v = self.wall_geometry()
        p, ps, n = self.p, self.law.pair_stiffness, self.domain.owned_rows()
        acc_t, acc_r = K.stiffness_pair_sums(
            ps,
            self.law.params,
            p.x,
            p.r,
            inv_m,
            inv_i,
            p.share,
            self.row_start,
            self.nbr,
            self.reach + self.skin,
        )
        acc_t, acc_r = self.domain.to_owners(acc_t), self.domain.to_owners(acc_r)
        return K.stiffness_rows_from(
            ps,
            acc_t[:n],
            acc_r[:n],
            self.wparams,
            self.wkind,
            g,
            v,
            p.x[:n],
            p.r[:n],
            inv_m[:n],
            inv_i[:n],
            self.skin,
        )

    def grains_moved(self):
        """After positions or velocities of owned grains were set by hand between steps (a
        coupling's shell): their copies on other ranks follow (collective when spread)."""

    def _carried_fields(self):
        """The carriers' per-grain values over the owned rows, one dict per carrier."""
        return [c.fields() for c in self.carriers]

    def _carried_back(self, fields):
        for c, f in zip(self.carriers, fields):
            c.take(f)

    # The restart records of a Simulation: each component, its layout version and its
    # attributes (femdem.io.records). Raise a component's version when its fields change.
    # (particles 2: Particles.length_scale, the graded samples' per-grain length factor)
    RESTART = {
        "particles": (2, ("p", "inv_m", "inv_i", "_mr2")),
        "list": (
            1,
            (
                "row_start",
                "nbr",
                "rev_start",
                "rev_k",
                "hist",
                "touch",
                "cf",
                "events",
                "flip",
                "x_ref",
                "reach",
                "skin",
                "rebuilds",
                "reorder_every",
                "_chunks",
                "_chunked_at",
            ),
        ),
        "walls": (
            1,
            (
                "walls",
                "wparams",
                "wkind",
                "whist",
                "_wall_rows",
                "_wall_start",
                "_wref",
                "_fw",
                "_tw",
                "_ncw",
                "_react",
                "wall_tol",
            ),
        ),
        "fixes": (1, ("fixes",)),
        "ledger": (1, ("_L", "_driven_extra", "_lock_extra")),
        "law": (1, ("law", "law_state")),
        "run": (
            1,
            (
                "steps",
                "time",
                "dt",
                "dt_stable",
                "dt_changes",
                "auto_dt",
                "safety",
                "step_bound",
                "alpha",
                "visc",
                "gravity",
                "allow_unstable",
                "blowup_factor",
                "on_outgrown",
                "outgrown",
                "timers",
                "_timed_from",
                "nchunks",
                "nthreads",
                "parallel",
                "cache_bytes",
                "_pair_out",
                "_int_out",
                "_stats",
                "active_pairs",
                "unconverged_returns",
            ),
        ),
    }
    # made again after a restart: the compiled stepping, the domain, the carriers (their
    # owners register them again)
    TRANSIENT = ("_stepping", "_domain", "carriers", "_scales_of")

    def __getstate__(self):
        """The Simulation as restart records, one per component of ``RESTART``; attributes a
        script set on it travel in a "script" dict as they are."""
        from ..io import records

        state = {k: v for k, v in self.__dict__.items() if k not in self.TRANSIENT}
        out = {}
        for name, (version, attrs) in self.RESTART.items():
            out[name] = records.make(name, version, {a: state.pop(a) for a in attrs if a in state})
        out["script"] = state
        return out

    def __setstate__(self, state):
        from ..io import records

        where = f"{type(self).__name__} checkpoint"
        if "script" not in state:
            raise InputError(
                f"{where}: saved before the restart records (by a femdem of before 2026-12-24, "
                "commit b7c47e3 or older); start the run afresh, or resume with that femdem."
            )
        for name, (version, attrs) in self.RESTART.items():
            self.__dict__.update(records.read(state.get(name), name, version, attrs, where))
        self.__dict__.update(state["script"])
        self.carriers = []
        self.law_state.link(self)

    def pair_scales(self):
        """The grains' length scales as the pair kernels take them: ``Particles.length_scale``,
        or an empty array when every row's scale is 1 (an ungraded sample: the soft-rock kernel
        then keeps the law's lengths and sets a bond's material once a chunk, the same numbers
        for less work). Looked at again whenever the rows change (a rebuild, new ghosts)."""
        ls = self.p.length_scale
        key = (id(ls), ls.shape[0], self.rebuilds)
        seen = self.__dict__.get("_scales_of")
        if seen is None or seen[0] != key:
            graded = ls.shape[0] > 0 and (ls.min() != 1.0 or ls.max() != 1.0)
            seen = self._scales_of = (key, graded)
        return ls if seen[1] else _UNGRADED

    def pair_reach(self):
        """How far apart the list and the pair kernel take pairs: (the list's gap beyond the
        radii, m; per grain halves of the pair reach to add, m, or None; the reach the pair
        kernel is given, m). A graded sample's pair reaches its law's times the pair's scale
        (the mean of its grains'), so a pair of fine grains is listed and visited within its
        own reach, not the coarse pairs' (docs/performance.md has what that saves). Ungraded:
        the one reach."""
        if self.pair_scales().size:
            base = self.kernel_reach()
            return self.skin, 0.5 * base * self.p.length_scale, base
        return self.reach + self.skin, None, self.reach

    def kernel_reach(self):
        """The reach the pair kernel is given (m): ``pair_reach()``'s last, without making its
        per-grain halves (the stepping asks for it at every call)."""
        return float(self.law.interaction_range) if self.pair_scales().size else self.reach

    def rebuild_list(self, reorder=False):
        """Build the neighbour list now, carrying every pair's history over (``reorder``: sort
        the particles by cell first). Stepping does this by itself when a grain has moved half
        the skin."""
        t0 = time.perf_counter()
        p = self.p
        n = p.n
        old_row_start, old_nbr, old_hist, old_touch = (
            self.row_start,
            self.nbr,
            self.hist,
            self.touch,
        )
        # what the new list replaces and the history transfer does not read goes first (the
        # peak memory is at this rebuild, old and new lists side by side)
        self.cf = self.events = self.rev_start = self.rev_k = self.x_ref = None
        if reorder:
            order = cell_order(p.x, p.r, self.reach + self.skin)
            carried = self._carried_fields()
            p.permute(order)
            self.whist = np.ascontiguousarray(self.whist[:, order])
            self.law_state.permuted(order)
            self._carried_back([{k: a[order] for k, a in f.items()} for f in carried])
            old_of_new = order.astype(np.int64)
        else:
            old_of_new = np.arange(n, dtype=np.int64)
        extra, halo, _ = self.pair_reach()
        row_start, nbr, rev_start, rev_k = build_list(p.x, p.r, extra, halo=halo)
        hist = np.zeros((nbr.size, self.law.n_history))
        touch = np.zeros(nbr.size, np.uint8)
        if old_nbr.size:
            transfer_history(
                row_start,
                nbr,
                old_row_start,
                old_nbr,
                old_of_new,
                old_hist,
                old_touch,
                self.flip,
                hist,
                touch,
            )
        self.row_start, self.nbr, self.rev_start, self.rev_k = row_start, nbr, rev_start, rev_k
        self.hist, self.touch = hist, touch
        self.cf = np.zeros((nbr.size, K.N_CF))
        # one byte per listed pair for a law that flags pairs (a bond that broke: its mode)
        self.events = np.zeros(nbr.size if self.law.pair_events else 0, np.uint8)
        self.x_ref = p.x.copy()
        self.inv_m = p.inv_mass()
        self.inv_i = p.inv_inertia()
        self._chunks = self._cut_chunks()  # (after the arrays whose bytes decide the kind)
        self._chunked_at = self.steps
        self._mr2 = float(np.sum(p.m * p.r**2))
        self._wall_lists()
        self.rebuilds += 1
        self.timers["neighbours"] += time.perf_counter() - t0

    def _cut_chunks(self):
        """The chunks of the step's kernels (``kernels.step_chunks``; one run per thread; shared
        by the kernels when the scene outgrows the cache, SHARED_CHUNKS_CACHES)."""
        return K.step_chunks(
            self.row_start,
            self.touch,
            self.rev_start,
            self.rev_k,
            self.nchunks,
            self.nthreads if self.parallel else 1,
            self.state_bytes() > SHARED_CHUNKS_CACHES * self.cache_bytes,
        )

    def state_changed(self):
        """Call after changing radii, masses, shares or flags by hand: rebuilds the list, re-checks
        the
        step and restarts the energy ledger (the change did work the ledger cannot see)."""
        self.p.inertia = 0.4 * self.p.m * self.p.r**2
        self.rebuild_list(reorder=False)
        self.refresh_stable_step()
        self.reset_ledger()

    def stable_dt(self):
        """Critical time step (s) of the current contact network: 2 / sqrt(lambda_max), with
        lambda_max bounded from above by Gershgorin's theorem over translational and
        rotational degrees of freedom, counting pairs within the skin as contacts (with
        ``step_bound="eigen"`` the largest eigenvalue itself, ``network_eigenvalue``), and
        raised by (1 + local_damping)."""
        if self.step_bound == "eigen":
            lam = self.network_eigenvalue()
        else:
            g, v = self.wall_geometry()
            rows = K.stiffness_rows(
                self.law.pair_stiffness,
                self.law.params,
                self.wparams,
                self.wkind,
                g,
                v,
                self.p.x,
                self.p.r,
                self.p.inv_mass(),
                self.p.inv_inertia(),
                self.p.share,
                self.row_start,
                self.nbr,
                self.reach + self.skin,
                self.skin,
            )
            lam = float(rows.max()) if rows.size else 0.0
        # local damping adds alpha |F| to the restoring force when the velocity opposes it
        lam *= 1.0 + self.alpha
        return 2.0 / math.sqrt(lam) if lam > 0 else math.inf

    def network_eigenvalue(self, iterations=EIG.ITERATIONS, margin=EIG.MARGIN):
        """The largest eigenvalue (1/s^2) of M^-1/2 K M^-1/2 over the network the Gershgorin
        bound covers (pairs within the list's reach and walls within the skin, each with the
        largest stiffness its law may give it before the next rebuild): the Rayleigh quotient
        after ``iterations`` of power iteration, times 1 + ``margin``."""
        p, n = self.p, self.domain.owned_rows()
        g, v = self.wall_geometry()
        sm, si = np.sqrt(p.inv_mass()), np.sqrt(p.inv_inertia())
        apply = EIG.network_operator(self.law)
        args = (
            self.law.params,
            self.wparams,
            self.wkind,
            g,
            v,
            p.x,
            p.r,
            sm,
            si,
            p.share,
            self.row_start,
            self.nbr,
            self.reach + self.skin,
            self.skin,
            n,
        )
        full, full_y = np.empty((p.n, 6)), np.empty((p.n, 6))

        # (a spread scene: X on the owned rows to its ghosts, their sums back to the owners)
        def operator(X, Y):
            full[:] = self.domain.to_ghosts(X)
            apply(*args, full, full_y)
            Y[:] = self.domain.to_owners(full_y)

        active = np.concatenate(
            [np.repeat(sm[:n, None] > 0, 3, axis=1), np.repeat(si[:n, None] > 0, 3, axis=1)], axis=1
        )
        lam, _ = EIG.largest_eigenvalue(
            operator,
            EIG.start_vector(p.ids[:n]),
            active,
            iterations,
            dot=lambda a, b: self.domain.sum(float(np.sum(a * b))),
        )
        return lam * (1.0 + margin)

    # ------------------------------------------------------------------ stepping
    def step(self, n=1, ramp=None):
        """Advance ``n`` time steps (``run(n, ramp=ramp)``); returns the steps taken."""
        self.run(n, ramp=ramp)
        return int(n)

    def pair_forces(self, dt, into=None):
        """One call of the law's pair kernel over a step ``dt`` (s; 0: the forces at the present
        positions with no increment of the springs); each particle's side of its row goes into
        ``into`` = (force, torque, contacts) arrays, by default new ones (returned), so that
        ``Particles.f`` keeps the last step's forces."""
        p = self.p
        if into is None:
            into = (np.zeros((p.n, 3)), np.zeros((p.n, 3)), np.zeros(p.n, p.ncontact.dtype))
        self.law.pair_kernel(self.parallel)(
            self.law.params,
            p.x,
            p.v,
            p.w,
            p.r,
            self.inv_m,
            p.share,
            self.pair_scales(),
            self.row_start,
            self.nbr,
            self.hist,
            self.touch,
            self.cf,
            *into,
            self.events,
            self.kernel_reach(),
            dt,
            self._chunks[0],
            self._pair_out,
        )
        return into

    def _after_pair_events(self, when):
        """Hand the pairs the last pair-kernel call flagged to the law (``when``: s)."""
        if self._pair_out[:, K.O_EVENTS].sum() > 0:
            self.law_state.after_events(when)

    # ------------------------------------------------------------------ bonds (the law's)
    def install_bonds(self, pairs):
        """Bond the pairs of particles given by their original ids (``(k, 2)``, e.g.
        ``Sample.bonds``); only with a bonded law. Grains left without a bond get their spin
        locked when the law locks spins. Returns the number of bonds installed."""
        return self.law_state.install_bonds(pairs)

    def intact_bonds(self):
        """Number of intact bonds (0 for a law without bonds)."""
        return self.law_state.intact_bonds()

    def bonded_pairs(self):
        """The intact bonds as (k, 2) particle rows in the current order (``p.x[rows]``)."""
        return self.law_state.bonded_pairs()

    def broken_bonds(self):
        """The broken-bond events so far: a dict of arrays time (s), id_i, id_j (original
        ids), x (contact point, m, (k, 3)) and mode (tension, compression, shear, bending)."""
        return self.law_state.broken_bonds()

    def lock_spins(self, rows):
        """Lock the spins of particles ``rows`` (indices in the current order; on a distributed
        scene owned rows, and collective): their rotational energy is booked as dissipated
        (with the bonds, whose loss locks them)."""
        p = self.p
        rows = rows[(p.flags[rows] & SPIN_LOCKED) == 0]
        e = 0.5 * float(np.sum(p.inertia[rows] * np.sum(p.w[rows] ** 2, axis=1)))
        if self._L[ST.L_COUNT] > 0:  # (the same on every rank: the ledger is the scene's)
            self._book("dissipated_bond", self.domain.sum(e))  # with the step that broke the bond
        else:
            self._lock_extra += e  # (added over the ranks with the next step)
        p.flags[rows] |= SPIN_LOCKED
        p.w[rows] = 0.0
        self.inv_i[rows] = 0.0
        self._spins_changed()

    def run(self, nsteps, callback=None, every=0, progress=False, desc="DEM", ramp=None):
        """Run ``nsteps`` steps; ``callback(sim)`` every ``every`` steps; optional progress bar.
        The steps run in compiled code and come back to Python only for a list rebuild, a bond
        that broke, a callback, the progress bar or the end. ``ramp``: a ``walls.SpeedRamp``
        whose wall takes, at each step, the speed the ramp gives at that step's start (as if
        ``ramp.apply(sim.time)`` were called before each step; in compiled code)."""
        bar = None
        if progress:
            from ..io.progress import progress_bar

            bar = progress_bar(nsteps, desc)
        left = int(nsteps)
        while left > 0:
            chunk = left
            if callback is not None and every:
                chunk = min(chunk, every - self.steps % every)
            if bar is not None:
                chunk = min(chunk, max(1, int(nsteps) // 200))
            k = self._advance(chunk) if ramp is None else self._advance_ramped(chunk, ramp)
            left -= k
            if bar is not None:
                bar.update(k)
            if callback is not None and every and self.steps % every == 0:
                callback(self)
        if bar is not None:
            bar.close()

    def _stepping_function(self):
        """The compiled stepping loop for this scene's law, threads and damping (looked up
        once per combination: the look-up costs more than a small scene's step)."""
        key = (self.parallel, self._damped())
        cache = self.__dict__.get("_stepping")
        if cache is None or cache["law"] is not self.law:  # (a law swapped in by hand)
            cache = self._stepping = {"law": self.law}
        if key not in cache:
            cache[key] = ST.advance_function(self.law, *key)
        return cache[key]

    def _servo_arrays(self):
        """The servos' rows for the compiled stepping (none when a fix is stepped in Python:
        every fix's end of step is then taken there)."""
        servos = self.servos
        if not servos or self.between_steps():
            return _NO_SERVOS
        rows = [s.arrays(self.walls) for s in servos]
        return (
            np.array([r[0] for r in rows], np.int64).reshape(-1, ST.N_SERVO_I),
            np.array([r[1] for r in rows], np.float64).reshape(-1, ST.N_SERVO_F),
        )

    def between_steps(self):
        """Whether a fix needs Python after every step."""
        return any(f.between_steps for f in self.fixes)

    def _step_scalars(self):
        """The stepping's scalars for one call (``stepper.S_*``): the step, the dampings, the
        reach, the rebuild, blow-up and wall-travel thresholds, the roundoff floor, the driven
        and locked energy still to book and whether an external force acts (the last two over
        the scene's ranks: collective when spread)."""
        d = self.domain
        extra = (self._driven_extra, self._lock_extra)
        fext = bool(self.p.f_ext[: d.owned_rows()].any())
        if d.spread:
            extra = d.sum(np.array(extra))
            fext = d.sum(float(fext)) > 0.0
        scal = np.zeros(ST.N_SCAL)
        # (the roundoff floor: the energy of every particle moved by 1e-6 of its radius per
        # step; a scene at rest with touching grains otherwise trips on 1e-27 J of noise)
        scal[_SCALAR_SLOTS] = (
            self.dt,
            self.alpha,
            self.visc,
            self.kernel_reach(),
            (0.5 * self.skin) ** 2,
            self.blowup_factor,
            1e-12 * self._mr2 / self.dt**2,
            extra[0],
            extra[1],
            0.5 * self.skin,
            float(fext),
        )
        return scal

    def _advance(self, nsteps):
        """Up to ``nsteps`` steps in compiled code, then what only Python does (rebuild, bond
        events, errors). Returns the steps taken."""
        call = self.compiled_call(nsteps)
        t0 = time.perf_counter()
        k, status = call.fn(call.nsteps, *call.args)
        return self.after_compiled_call(call, k, status, time.perf_counter() - t0)

    def _advance_ramped(self, nsteps, ramp):
        """``_advance`` with the wall of ``ramp`` (a SpeedRamp) at the ramp's speed at the start
        of each step: while it ramps, the steps one by one in one compiled loop
        (``ramped.ramped_run_function``; one call a step where a fix needs Python after every
        step or the scene is spread), then as ``_advance``. Returns the steps taken."""
        if not ramp.apply(self.time):
            return self._advance(nsteps)
        if self.between_steps() or self.domain.spread:
            return self._advance(1)
        call = self.compiled_call(nsteps)
        out = np.zeros(ramped.N_OUT, np.int64)
        fn = ramped.ramped_run_function(call.fn)
        t0 = time.perf_counter()
        fn(call.nsteps, call.args, ramp.row(self.walls), out)
        k, status = int(out[ramped.TAKEN]), int(out[ramped.STATUS])
        return self.after_compiled_call(call, k, status, time.perf_counter() - t0)

    def compiled_call(self, nsteps):
        """What one call of the compiled stepping takes for up to ``nsteps`` steps: a
        ``CompiledCall`` (its ``fn(nsteps, *args)`` returns (steps, status)), the per-call
        scalars, wall rows and clock made afresh. A caller that takes the stepping into its own
        compiled loop (the coupling) makes one, calls ``fn`` there, and hands it back to
        ``after_compiled_call``."""
        p = self.p
        if self.between_steps():
            nsteps = 1  # (a fix is then called here after every step)
        # (at fixed step counts: a run cut into other calls sums in the same chunks)
        if self.parallel:
            if self.steps - self._chunked_at >= RECHUNK_STEPS:
                self._chunks = self._cut_chunks()
                self._chunked_at = self.steps
            nsteps = min(nsteps, self._chunked_at + RECHUNK_STEPS - self.steps)
        g, wv = self.wall_geometry()
        sv_i, sv_f = self._servo_arrays()
        scal = self._step_scalars()
        clock = np.array([self.time, self.time])
        if any(
            wl.displacement(g[k], self._wref[k]) > 0.5 * self.skin
            for k, wl in enumerate(self.walls)
        ):
            self._wall_lists()  # walls moved by hand since their lists were made
        args = (
            self.law.params,
            self.wparams,
            self.wkind,
            g,
            wv,
            self._wref,
            self.whist,
            self._wall_start,
            self._wall_rows,
            self._react,
            p.x,
            p.v,
            p.w,
            p.f,
            p.t,
            p.r,
            p.m,
            self.inv_m,
            self.inv_i,
            p.flags,
            self.x_ref,
            p.ncontact,
            p.f_ext,
            p.share,
            self.pair_scales(),
            self._fw,
            self._tw,
            self._ncw,
            self.row_start,
            self.nbr,
            self.rev_start,
            self.rev_k,
            self.hist,
            self.touch,
            self.cf,
            self.events,
            self.gravity,
            scal,
            sv_i,
            sv_f,
            self._L,
            clock,
            self._stats,
            self._chunks,
            self._pair_out,
            self._int_out,
        )
        rechunk = self._chunked_at + RECHUNK_STEPS - self.steps if self.parallel else -1
        return CompiledCall(
            self._stepping_function(),
            int(nsteps),
            args,
            g,
            wv,
            scal,
            clock,
            self._stats,
            self._stats.copy(),
            rechunk,
        )

    def after_compiled_call(self, call, k, status, wall):
        """After ``call`` (a ``compiled_call``) took ``k`` steps in ``wall`` seconds and ended
        with ``status``: the phase timers, the clock and counters, the law's pair events, the
        walls' new state, errors, and the list's rebuild (``_end_call``). Returns ``k``."""
        p = self.p
        d = self._stats - call.stats_before
        per_cycle = wall / d[ST.T_CALL] if d[ST.T_CALL] > 0 else 0.0
        for name, slot in (
            ("pairs", ST.T_PAIRS),
            ("integrate", ST.T_INTEGRATE),
            ("walls", ST.T_WALLS),
            ("ledger", ST.T_LEDGER),
        ):
            self.timers[name] += d[slot] * per_cycle
        self.time = float(call.clock[0])
        self.steps += int(k)
        self._driven_extra = 0.0
        self._lock_extra = 0.0
        self.unconverged_returns = int(self._stats[ST.T_UNCONV])
        self.active_pairs = int(self._stats[ST.T_ACTIVE])
        if self.between_steps():
            for fix in self.fixes:
                fix.end_of_step(self)
        # (a step that broke bonds may also have ended the call for a rebuild or the walls)
        self._after_pair_events(float(call.clock[1]))
        self._end_call(
            status,
            call.g,
            call.wv,
            status == ST.REBUILD
            or (status != ST.DONE and K.max_travel2(p.x, self.x_ref) > (0.5 * self.skin) ** 2),
        )
        return int(k)

    def _culprit(self):
        """Which grain went first, where, and the likely cause, for an instability's message."""
        p = self.p
        bad = ~np.isfinite(p.x).all(axis=1) | ~np.isfinite(p.v).all(axis=1)
        speed = np.linalg.norm(np.where(bad[:, None], 0.0, p.v), axis=1)
        i = int(np.argmax(bad)) if bad.any() else int(np.argmax(speed))
        where = (
            f"grain id {int(p.ids[i])} (non-finite)"
            if bad[i]
            else f"grain id {int(p.ids[i])} at ({', '.join(f'{c:.4g}' for c in p.x[i])}) m, "
            f"{speed[i]:.3g} m/s"
        )
        walls = max((float(np.linalg.norm(w.velocity)) for w in self.walls), default=0.0)
        if self.dt > self.dt_stable:
            cause = (
                f"the step: dt = {self.dt:.4g} s is above the stable step {self.dt_stable:.4g} s; "
                "lower 'dt' (or drop allow_unstable_dt)"
            )
        elif walls * self.dt > 0.05 * float(p.r.min()):
            cause = (
                f"the rate: a wall moves {walls:.3g} m/s, {walls * self.dt / p.r.min():.2g} of the "
                "smallest radius a step; slow it"
            )
        else:
            cause = (
                f"a stiffness the stable step ({self.dt_stable:.4g} s, dt = {self.dt:.4g} s) does "
                "not cover: a wall's or an outside force's; lower 'safety' or the wall's stiffness"
            )
        return f"first {where}; likely cause {cause}."

    def _end_call(self, status, g, wv, rebuild):
        """After a call of the compiled stepping: the walls take their new geometry and
        reactions, a failed call raises, then the wall lists or (``rebuild``) the whole list
        and the stable step are renewed."""
        for wi, wl in enumerate(self.walls):
            wl.set_geometry(g[wi], wv[wi])
            wl.moved = g[wi, PREV : PREV + 4].copy()
            wl.set_reaction(self._react[wi])
        who = type(self).__name__
        if status == ST.CLOSED:
            wl = next(w for w in self.walls if isinstance(w, Cylinder) and w.radius <= 0)
            raise InputError(
                f"Cylinder '{wl.name}': radius reached {wl.radius:g} m; lower its radial_velocity."
            )
        if status == ST.NONFINITE:
            raise InstabilityError(
                f"{who}: non-finite particle positions at step {self.steps} (t = {self.time:.6g} "
                "s); "
                f"{self._culprit()}"
            )
        if status == ST.BLOWUP:
            bal = self.energy_balance()
            raise InstabilityError(
                f"{who}: energy blow-up at step {self.steps} (t = {self.time:.6g} s): "
                f"{bal['created']:.4g} J created from nothing against an energy scale of "
                f"{bal['scale']:.4g} J; {self._culprit()}"
            )
        if status == ST.WALLS:
            self._wall_lists()
        if rebuild:
            self.rebuild_list(
                reorder=self.reorder_every > 0 and self.rebuilds % self.reorder_every == 0
            )
            self.refresh_stable_step()
            if not self.auto_dt and self.dt > self.dt_stable and not self.allow_unstable:
                why = (
                    f"{who}: at t = {self.time:.6g} s the stable step fell to {self.dt_stable:.4g} "
                    "s, "
                    f"below dt = {self.dt:.4g} s (contacts stiffened)."
                )
                if self.on_outgrown == "raise":
                    raise StepOutgrownError(why + " Restart with a smaller 'dt'.")
                if self.outgrown is None:
                    self.outgrown = why

    # ------------------------------------------------------------------ energy ledger
    def reset_ledger(self):
        """Start the energy balance afresh at the next step."""
        self._L = np.zeros(ST.N_LEDGER)
        self._driven_extra = 0.0
        self._lock_extra = 0.0

    def ledger_state(self):
        """The energy ledger as it stands: its running sums (a copy) and the driven and lock
        energies waiting to be booked with the next step. A scene rebuilt from this one (spread
        over ranks) carries its books on with ``take_ledger``."""
        return self._L.copy(), self._driven_extra, self._lock_extra

    def take_ledger(self, state):
        """Go on with the books ``state`` of ``ledger_state()``."""
        L, driven, lock = state
        self._L, self._driven_extra, self._lock_extra = (
            np.array(L, float),
            float(driven),
            float(lock),
        )

    def _book(self, name, amount):
        """Add ``amount`` (J) to the last step's increment ``name`` (and its running sum)."""
        q = ST.INC.index(name)
        L = self._L
        L[ST.ACC + q] += amount
        L[ST.LAST + q] += amount
        if L[ST.L_COUNT] == 1:
            L[ST.FIRST + q] += amount  # the first step is also the last

    def add_driven_work(self, work):
        """Work (J) done on the DEM by driven particles moved by hand between steps (the
        kernel counts what they do moving at their prescribed velocity); booked with the next
        step."""
        self._driven_extra += float(work)

    def constrain(self, rows, dv, v_before):
        """Change the velocities of free particles ``rows`` by ``dv`` (m/s, (k, 3)) after a
        step, as a constraint force m dv / dt acting within it would have (the bridging tie):
        moves them by dt dv and books, with the step just taken, the constraint's work, the
        new kinetic energy and the changed works of gravity, applied forces and damping (the
        damping force stays the one of the unconstrained force). ``v_before``: their
        velocities before the step."""
        p, dt = self.p, self.dt
        m = p.m[rows][:, None]
        v_new = p.v[rows]
        vm = 0.5 * (v_before + v_new)
        dvm = 0.5 * dv
        fd = -self.alpha * np.abs(p.f[rows]) * np.sign(v_before) - self.visc * m * v_before
        # (spread over ranks: every rank its own rows, the ledger's the sums)
        books = self.domain.sum(
            np.array(
                [
                    dt * float(np.sum(m * self.gravity * dvm)),
                    dt * float(np.sum(p.f_ext[rows] * dvm)),
                    -dt * float(np.sum(fd * dvm)),
                    float(np.sum(m * dv * (vm + dvm))),
                    0.5 * float(np.sum(m * ((vm + dvm) ** 2 - vm**2))),
                ]
            )
        )
        self._book("work_gravity", float(books[0]))
        self._book("work_external", float(books[1]))
        self._book("dissipated_damping", float(books[2]))
        self._book("work_constraint", float(books[3]))
        dke = float(books[4])
        self._L[ST.L_NOW] += dke
        if self._L[ST.L_COUNT] == 1:
            self._L[ST.L_E0] += dke  # the ledger starts from the constrained state
        p.v[rows] = v_new + dv
        p.x[rows] += dt * dv
        self.grains_moved()

    def contact_forces(self):
        """Net contact force on every particle now (N, (n, 3)) without stepping: the pair
        forces at a zero step (no spring increments), gathered per particle."""
        f, _, _ = self.pair_forces(0.0)
        self._after_pair_events(self.time)  # (a bond found beyond reach breaks here too)
        on = self.touch.astype(bool)
        np.add.at(f, self.nbr[on], self.cf[on, :3])
        return f

    def energy_balance(self):
        """Energies (J) at the current time and the balance
        created = (kinetic + strain) - E0 - work_in + dissipated, which is ~0 when the ledger
        closes. Works are summed by the trapezoid rule over the steps."""
        L = self._L
        trap = {
            k: L[ST.ACC + q] - 0.5 * (L[ST.FIRST + q] + L[ST.LAST + q])
            for q, k in enumerate(ST.INC)
        }
        # a broken bond's pair goes on as an unbonded contact from its actual gap: the strain
        # energy that contact starts with is put in by the model (softrock/law.py)
        handover = float(L[ST.ACC + ST.INC.index("work_bond_handover")])
        work = (
            trap["work_gravity"]
            + trap["work_walls"]
            + trap["work_driven"]
            + trap["work_external"]
            + trap["work_constraint"]
            + handover
        )
        dissipated = (
            trap["dissipated_damping"]
            + trap["dissipated_contact_normal"]
            + trap["dissipated_contact_tangential"]
            + trap["dissipated_bond"]
        )
        now = {k: float(L[ST.L_NOW + q]) for q, k in enumerate(ST.NOW)}
        energy = now["kinetic_translation"] + now["kinetic_rotation"] + now["strain"]
        created, scale = ST.balance(L)
        return {
            **now,
            "work_gravity": trap["work_gravity"],
            "work_walls": trap["work_walls"],
            "work_driven": trap["work_driven"],
            "work_external": trap["work_external"],
            "work_constraint": trap["work_constraint"],
            "work_bond_handover": handover,
            "dissipated_damping": trap["dissipated_damping"],
            "dissipated_contact_normal": trap["dissipated_contact_normal"],
            "dissipated_contact_tangential": trap["dissipated_contact_tangential"],
            "dissipated_bond": trap["dissipated_bond"],
            "energy": energy,
            "E0": float(L[ST.L_E0]),
            "work": work,
            "dissipated": dissipated,
            "created": float(created),
            "scale": float(scale),
            "relative_error": float(created / scale),
        }

    # ------------------------------------------------------------------ reporting
    def scene_particles(self):
        """The whole scene's grains (here ``self.p``, in its current order; a distributed
        scene gathers them, by id, on every rank)."""
        return self.p

    def kinetic_energy(self):
        """Kinetic energy at the last step (J)."""
        return float(self._L[ST.L_NOW] + self._L[ST.L_NOW + 1])

    def contact_count(self):
        """Touching particle-particle pairs (overlap > -interaction range) at the last step."""
        return self.active_pairs

    def state_bytes(self):
        """Bytes held in the particle, list, contact and wall arrays."""
        arrays = [getattr(self.p, f) for f in Particles.FIELDS] + [
            self.row_start,
            self.nbr,
            self.rev_start,
            self.rev_k,
            self.hist,
            self.touch,
            self.cf,
            self.whist,
            self.x_ref,
            self.inv_m,
            self.inv_i,
            self.events,
        ]
        return int(sum(a.nbytes for a in arrays)) + self.law_state.nbytes()

    def _threading(self, threads, parallel):
        """(threaded kernels, chunks) of this scene on ``threads`` threads; ``parallel`` None:
        threaded from the law's ``parallel_min`` grains on, if there is more than one thread."""
        n = self.p.n
        par = (
            bool(parallel) if parallel is not None else (n >= self.law.parallel_min and threads > 1)
        )
        return par, max(1, min(n, 4 * threads))

    def use_threads(self, parallel=None):
        """Step on this process's Numba threads from now on: a scene pickled by a process with
        other threads (a run resumed on another machine, or started with NUMBA_NUM_THREADS=1)
        otherwise keeps the threads it was made with. ``parallel``: threaded kernels (None:
        from the law's ``parallel_min`` grains on, if there is more than one thread). The
        kernels give the same forces threaded and serial; sums over chunks (the ledger's
        energies, the walls' reactions) change at roundoff. Returns whether it changed."""
        threads = numba.get_num_threads()
        par, nchunks = self._threading(threads, parallel)
        if (threads, par) == (self.nthreads, self.parallel):
            return False
        self.nthreads, self.parallel, self.nchunks = threads, par, nchunks
        self._pair_out = np.zeros((self.nchunks, self._pair_out.shape[1]))
        self._int_out = np.zeros((self.nchunks, self._int_out.shape[1]))
        self._chunks = self._cut_chunks()
        self._chunked_at = self.steps
        return True

    def reset_timers(self):
        """Zero the phase timers (e.g. after a warm-up that should not be timed)."""
        self.timers.reset()
        self._timed_from = self.steps

    def timing_report(self, wall=None):
        """A table of wall time by phase (s and %) since the last reset_timers()."""
        return self.timers.report(
            wall=wall, steps=self.steps - self._timed_from, particles=self.p.n
        )
