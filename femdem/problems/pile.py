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
  small-strain triaxial test (``Calibration.elastic``), its density is rho_s (1 - n).
- The far field's outer boundary (r = R) is fixed in the continuum (radially fixed and held
  vertically: a roller on a curved face is not available on both back-ends); in the all-DEM
  reference the chamber wall and base are rigid and frictionless.
"""

import math
import pickle
import time
from dataclasses import asdict

import numpy as np

from ..dem import Servo
from ..dem.walls import SpeedRamp
from ..errors import InputError
from ..io import records
from ..io.cache import SAMPLES, samples_dir
from .calibration import Calibration

# (the stages' names stay importable from here: a checkpoint pickles the rock and its scene
# under this module's name)
from .pile_build import Rock, far_field, pile_wall
from .pile_ranks import placement
from .pile_record import PileRecorder, force_at, mean_force
from .pile_scene import ADDED_FIELDS, PAPER, SMOKE, SMOKE_GRADED, STEADY_D, PileScene
from .runner import run_records

__all__ = [
    "PAPER",
    "SMOKE",
    "SMOKE_GRADED",
    "STEADY_D",
    "PileRun",
    "PileScene",
    "Rock",
    "RUN_STATE_VERSION",
]

# the layout of PileRun.state() (a femdem.io.records record); a checkpoint of another is
# refused by name (one saved before the state had a version counts as version 0)
RUN_STATE_VERSION = 1


# ---------------------------------------------------------------------- the run
def check_resume(comm, resume, scene, backend, handshake, spread_over):
    """Refuse, on every rank and before any work, a run state (``resume``: rank 0's; spread:
    every rank's) of another version, another run (scene, back-end, handshake) or another
    spread of the DEM (``spread_over``: the ranks the DEM is spread over, 0 on rank 0 alone);
    returns whether the run resumes (collective)."""
    rank0 = comm.rank == 0
    resuming = comm.bcast(resume is not None, root=0)
    version = comm.bcast(
        records.version_of(resume) if rank0 and resume is not None else None, root=0
    )
    if resuming and version != RUN_STATE_VERSION:
        raise InputError(
            f"pile: the checkpoint holds a run state of version {version}; this femdem reads "
            f"version {RUN_STATE_VERSION} only: start afresh (or resume with the femdem that "
            "saved it)."
        )
    other = (
        rank0
        and resume is not None
        and not (
            same_scene(resume.get("scene"), scene)
            and (resume.get("backend"), resume.get("handshake")) == (backend, handshake)
        )
    )
    if comm.bcast(other, root=0):  # (refused on every rank)
        raise InputError(
            "pile: the checkpoint is of another run (scene, back-end or handshake differ); "
            "resume with the options the run was started with, or start afresh."
        )
    was = comm.bcast(resume.get("spread", 0) if rank0 and resume is not None else 0, root=0)
    if resuming and was != spread_over:
        raise InputError(
            f"pile: the checkpoint was saved by a run with its DEM "
            f"{f'spread over {was} ranks' if was else 'on rank 0'}, this one has it "
            f"{f'spread over {spread_over} ranks' if spread_over else 'on rank 0'}; resume "
            f"{f'with mpirun -n {was} --spread-dem' if was else 'without --spread-dem'}."
        )
    if resuming and spread_over:
        has = isinstance(resume, dict) and isinstance(resume.get("part"), dict)
        if not all(comm.allgather(has)):
            raise InputError(
                "pile: resuming a spread run needs every rank's own part of the checkpoint "
                "under 'part' (femdem.io.checkpoint.load_part, or this rank's state())."
            )
    return resuming


def same_scene(saved, scene):
    """Whether a checkpoint's scene (a dict) is ``scene``: a field that a later femdem added
    (``ADDED_FIELDS``) and the checkpoint does not name counts as at the value that keeps the
    saved run as it was."""
    now = asdict(scene)
    if not isinstance(saved, dict) or not set(saved) <= set(now):
        return False
    return {k: saved[k] if k in saved else ADDED_FIELDS.get(k) for k in now} == now


def coupling_n_sub(scene, handshake):
    """The DEM steps per continuum step a pile's coupling is asked for: the scene's ``n_sub``
    if set, else 1 with the bridging handshake (its tie exact at every DEM step: sub-cycled,
    it changes the pile's force, docs/coupling.md) and None (the largest the continuum's
    stable step allows) with the layer."""
    if scene.n_sub:
        return int(scene.n_sub)
    return 1 if handshake == "bridging" else None


class PileRun:
    """One pile test: ``backend`` "fem" or "fdm" (coupled, ``handshake`` "layer" or
    "bridging"), or None for the DEM filling the whole chamber (the reference; the chamber
    is then the scene's chamber_radius x chamber_height, which a coupled run compared with it
    shares). Collective over ``comm``. The rock is built on rank 0 and jacked there, or spread
    over the ranks with ``spread_dem``: the placement (``pile_ranks``) says which ranks step,
    record and save the DEM.

    ``resume``: a ``state()`` saved by an earlier run of the same scene, back-end and
    handshake (on rank 0; None elsewhere; with the DEM spread, every rank its own, which holds
    its part under "part"): the consolidated rock is taken from it instead of being built
    again, the far field, coupling and pile are set up as that run set them up, and the run's
    DEM, continuum, coupling and history continue from where it was saved (bit for bit on the
    same number of ranks and threads).

    ``nudge``: move every grain's coordinates this many floating-point steps up (ulps, towards
    +inf) once the rock is consolidated, before the far field and the pile see it: a roundoff
    twin of the same sample, whose spread against the run without it is the pile's noise floor
    (a checkpoint keeps the nudged rock, so a resumed run must give the same ``nudge``).
    """

    def __init__(
        self,
        scene,
        backend="fem",
        handshake="layer",
        comm=None,
        cache_dir=SAMPLES,
        log=print,
        resume=None,
        spread_dem=False,
        nudge=0,
    ):
        if comm is None:
            raise InputError(
                "PileRun: pass comm= (the ranks that run the pile together, e.g. MPI.COMM_WORLD)."
            )
        self.scene, self.backend, self.handshake = scene, backend, handshake
        self.comm = comm
        self.rank0 = self.comm.rank == 0
        # the DEM consolidated on rank 0, then jacked there or spread over the ranks
        self.where = placement(comm, spread_dem)
        self.spread = self.where.spread
        self.dem_here = self.where.here  # this rank steps (part of) the DEM
        self.log = log if self.rank0 else (lambda *a, **k: None)
        scene.check(all_dem=backend is None)
        resuming = check_resume(comm, resume, scene, backend, handshake, self.where.spread_over)
        self.t_start = time.perf_counter()
        R, H, t, Rc, Hc = scene.lengths()
        self.cache_dir = cache_dir = samples_dir(cache_dir)
        self.calibration = Calibration(scene, cache_dir)
        self.elastic = None
        # a resumed run keeps the far field it began with: measured again on another machine or
        # femdem, the rock's E can come out another (the calibration cube is a chaotic sample)
        kept = self._from_root(lambda: resume.get("elastic") if resume is not None else None)
        self.elastic_remeasured = backend is not None and resuming and kept is None
        if backend is not None and kept is not None:
            self.elastic = kept
            self.log(
                f"pile: far field E = {kept['E'] / 1e6:.1f} MPa, nu = {kept['nu']:.3f} (as the "
                "checkpointed run began)"
            )
        elif backend is not None and scene.far_E > 0:
            self.elastic = self.calibration.far_field()
            self.log(
                f"pile: far field E = {scene.far_E / 1e6:.1f} MPa, nu = {scene.far_nu:.3f} (given)"
            )
        elif backend is not None:
            self.elastic = self._from_root(self.calibration.far_field)
            self.log(
                f"pile: rock E = {self.elastic['E'] / 1e6:.1f} MPa, nu = {self.elastic['nu']:.3f} "
                f"(small-strain tests along {scene.elastic_axes} axes of a "
                f"{self.elastic['grains']}-grain cube: "
                f"E {', '.join(f'{x / 1e6:.0f}' for x in self.elastic['E_per_axis'])} MPa)"
            )
            if self.elastic_remeasured:
                self.log(
                    "pile: warning: the checkpoint does not keep the far field's E and nu (it "
                    "was saved by an older femdem): they were measured again, and "
                    "on another machine or femdem the measure can differ from the one the run "
                    "began with"
                )
        self.rock = None
        self._rock0 = None
        self._z_top = Hc  # the rock's initial top (Rock's z_top)
        info = None
        if self.rank0 and resume is not None:
            self._rock0 = resume["rock0"]
            self.rock = pickle.loads(self._rock0)
            info = resume["info"]
        elif self.rank0:
            zone = (R, H) if backend is not None else (Rc, Hc)
            self.rock = Rock(scene, zone[0], zone[1], z_top=Hc, cache_dir=cache_dir)
            steps = self.rock.consolidate()
            x = self.rock.sim.p.x
            for _ in range(nudge):
                np.nextafter(x, np.inf, out=x)
            # the consolidated rock as the coupling and the pile find it, for a restart
            self._rock0 = pickle.dumps(self.rock, protocol=5)
            info = {
                "grains": int(self.rock.sim.p.n),
                "bonds": int(self.rock.bonds0),
                "consolidation_steps": steps,
                "porosity_box": float(self.rock.box_porosity),
                "porosity_zone": float(self.rock.porosity),
                "lateral_stress_Pa": float(self.rock.lateral_stress),
                "nudge_ulps": int(nudge),
            }
            if scene.graded:  # how many grains of each size class the grade made
                ls = self.rock.sim.p.length_scale
                info["grains_by_scale"] = {
                    "fine": int(np.sum(ls == 1.0)),
                    "transition": int(np.sum((ls > 1.0) & (ls < scene.grade_ratio))),
                    "coarse": int(np.sum(ls == scene.grade_ratio)),
                }
        self.info = self.comm.bcast(info, root=0)
        if self.info.get("nudge_ulps", 0) != nudge:  # (every rank: a resumed run's rock)
            raise InputError(
                f"PileRun: nudge={nudge} (--nudge), but the checkpoint's rock was nudged by "
                f"{self.info.get('nudge_ulps', 0)} ulps: resume with that, or start afresh."
            )
        self.log(
            f"pile: DEM zone {self.info['grains']} grains, {self.info['bonds']} bonds, porosity "
            f"{self.info['porosity_zone']:.3f} (box sample {self.info['porosity_box']:.3f}), "
            "consolidated to "
            f"p0 in {self.info['consolidation_steps']} steps"
        )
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
            self.sim, place = self.where.distribute(self.sim, self.rock)
            from ..coupling import Coupling

            # pad: a surface grain of the shell may stand up to a grain above the mesh's top
            self.cp = Coupling(
                self.sim,
                self.cont,
                self.overlap,
                handshake=handshake,
                comm=self.comm,
                pad=scene.d50,
                fit_dt=handshake == "bridging",
                n_sub=coupling_n_sub(scene, handshake),
                mass_scaling=(scene.mass_scaling or None) if handshake == "layer" else None,
            )
        else:
            if self.rank0 and scene.outer == "stress":  # the all-DEM chamber wall held at p0
                self.sim.servos = [
                    Servo(
                        self.rock.cylinder,
                        scene.p0,
                        relax=0.05,
                        vmax=2e-5 * scene.rock.d00 / self.sim.dt,
                    )
                ]
            self.sim, place = self.where.distribute(self.sim, self.rock)
        self.surface0 = None
        self.pile = None
        self.tip0 = None
        if self.dem_here:
            self.surface0, lo = place
            self.pile = pile_wall(scene, self.surface0)
            self.pile.point[2] -= lo
            # (collective when spread: every rank its own copy of the pile)
            self.sim.add_wall(self.pile)
            self.tip0 = float(self.pile.point[2])
            # the ramp counts from here (the rock's consolidation took time too)
            self.t_jack0 = self.sim.time
        self.t_setup = time.perf_counter() - self.t_start
        self.recorder = PileRecorder(
            scene,
            self.info["bonds"],
            self.tip0,
            self.surface0,
            self._z_top,
            comm,
            spread=self.spread,
            coupling=self.cp,
            overlap=self.overlap,
            log=self.log,
        )
        self._k = 0  # continuum steps (DEM steps all-DEM) done by run()
        self.finished = False  # run() reached the final depth (or max_steps)
        self.wall_before = 0.0  # wall time of the runs this one resumed, s
        # their jacking's wall time, s (None: resumed from a checkpoint that did not keep it)
        self.jack_before = 0.0
        self._jack_done = 0.0  # this process's finished run() calls, s
        self._t_loop = None  # when the run() under way started its loop
        self.refits = 0  # times the steps were chosen again after an outgrown step
        if resuming:
            self._restore(resume)

    def _from_root(self, value):
        """Rank 0's ``value()`` on every rank (collective; ``value`` is called on rank 0 only)."""
        return self.comm.bcast(value() if self.rank0 else None, root=0)

    # ------------------------------------------------------------------ restart
    def state(self):
        """The whole run as a picklable dict (collective; rank 0's is complete, the others
        None): the scene, the consolidated rock as the run started from it, the rock now (its
        Simulation with walls, pile, bonds, contact history and ledger), the coupling's and
        the continuum's state, the history rows and the loop's position. With the DEM spread,
        every rank's dict holds its own part under "part" (its DistributedSimulation and its
        shell's coupling state) and rank 0's the rest ("rock" is then None)."""
        cp = self.cp.state() if self.cp is not None else None
        dem, part = self.where.split(self.sim, self.rock, cp)
        if not self.rank0:
            return None if part is None else {"part": part}
        st = records.make(
            "pile run",
            RUN_STATE_VERSION,
            {
                "scene": asdict(self.scene),
                "backend": self.backend,
                "handshake": self.handshake,
                "rock0": self._rock0,
                "info": self.info,
                "elastic": self.elastic,
                **dem,
                **self.recorder.state(),
                "k": self._k,
                "finished": self.finished,
                "wall_s": self.wall_before + time.perf_counter() - self.t_start,
                "jack_s": self.jacking_s(),
            },
        )
        if part is not None:
            st["part"] = part
        return st

    def save(self, checkpoint, steps, case_state=None):
        """Write ``state()`` with ``case_state()`` (rank 0) under "case" to ``checkpoint`` (a
        femdem.io.checkpoint.Checkpoints; collective): one file, or with the DEM spread a set
        of per-rank parts and rank 0's main file."""
        st = self.state()
        part = st.pop("part", None) if st is not None else None
        if self.rank0:
            st["case"] = case_state() if case_state else None
        self.where.write(checkpoint, st if self.rank0 else None, part, steps)

    def _restore(self, st):
        # the ranks that step the DEM take their DEM and the loop's rows and counters
        rock, sim, loop, mine = self.where.restore(st)
        if rock is not None:
            self.rock = rock
        if self.dem_here:
            self.sim = sim
            was = sim.nthreads
            # (a rock pickled by a process on other threads would keep stepping on those)
            if not self.spread and sim.use_threads():
                self.log(
                    f"pile: the checkpoint's DEM stepped on {was} thread(s), this process has "
                    f"{sim.nthreads}: it goes on {'threaded' if sim.parallel else 'serial'} (the "
                    "same forces; sums over chunks at roundoff)"
                )
            piles = [w for w in self.sim.walls if w.name == self.pile.name]
            if len(piles) != 1:
                raise InputError("pile: the checkpoint's DEM has no pile wall; start afresh.")
            self.pile = piles[0]
            self.recorder.load(loop)
            self._k, self.wall_before, self.finished = loop["k"], loop["wall_s"], loop["finished"]
            self.jack_before = loop.get("jack_s")
        self._k, self.finished = self.comm.bcast((self._k, self.finished), root=0)
        if self.cp is not None:
            self.cp.set_state(mine, sim=self.sim)
        outgrown = self._from_root(lambda: self.sim.outgrown)
        if outgrown:  # stopped because the fixed step no longer held: choose the steps again
            old = self._from_root(lambda: self.sim.dt)
            if self.cp is not None:
                dt, n = self.cp.refit_steps()
            else:
                if self.dem_here:
                    self.sim.set_dt(None)
                dt, n = self._from_root(lambda: self.sim.dt), 1
            self.refits += 1
            self.log(
                "pile: resuming with the step re-derived for the stiffer network: DEM dt "
                f"{old:.4g} -> {dt:.4g} s, {n} DEM step(s) per continuum step"
            )

    # ------------------------------------------------------------------ measures (rank 0)
    @property
    def rows(self):
        """The history rows (rank 0; every rank when spread)."""
        return self.recorder.rows

    @property
    def warned_shell(self):
        return self.recorder.warned_shell

    def shoulder_depth(self):
        """Depth of the cone shoulder below the initial surface, m (negative above it)."""
        return self.recorder.shoulder_depth(self.pile)

    def record(self, cont_energy=0.0):
        """One history row (rank 0; spread: every rank, collective); ``cont_energy``: the far
        field's kinetic + strain energy (J)."""
        # (the run's wall time over every process it was resumed in, as its state keeps it)
        return self.recorder.record(
            self.sim, self.pile, cont_energy, self.wall_before + time.perf_counter() - self.t_start
        )

    def pile_overlap_max(self):
        """Deepest pile-grain overlap seen at the recorded rows, in d50 S."""
        return self.recorder.overlap_max / self.scene.d50

    # ------------------------------------------------------------------ jacking
    def run(
        self,
        records=200,
        callback=None,
        progress=False,
        max_steps=None,
        checkpoint=None,
        case_state=None,
    ):
        """Jack the pile from above the surface until the shoulder is ``scene.depth`` D below
        it (or until ``max_steps`` DEM steps since the start); record ``records`` rows on the
        way (rows are spaced for the whole depth). ``checkpoint``: a
        femdem.io.checkpoint.Checkpoints on every rank; at a record where it is due (or after
        SIGTERM / Ctrl-C on any rank) the run's ``state()`` is saved, with
        ``case_state()`` (rank 0) under "case", and after a signal the run exits. A resumed
        run continues the loop where it was saved. Returns the history rows (rank 0; []
        elsewhere)."""
        sc = self.scene
        if self.finished and max_steps is None:  # a resumed run that had already ended
            self.t_jack = 0.0
            self.wall = time.perf_counter() - self.t_start
            return self.rows
        dt = self._from_root(lambda: self.sim.dt)
        n_sub = self.cp.n if self.cp is not None else 1
        travel = self._from_root(
            lambda: self.tip0 - self.surface0 + sc.cone_height() + sc.depth * sc.diameter
        )
        total = int(math.ceil(travel / (sc.velocity * dt)))
        self.total_steps = total
        every = max(1, total // (records * n_sub))  # continuum steps per record
        bar = None
        if progress and self.rank0:
            from ..io.progress import progress_bar

            bar = progress_bar(total, "pile")
        t_ramp = sc.ramp * sc.diameter / sc.velocity * 2.0  # travel during the ramp = ramp D
        k = self._k
        if bar is not None and k:
            bar.update(k * n_sub)
        if k == 0:  # (a resumed run keeps the timers of the part before)
            if self.dem_here:
                self.sim.reset_timers()
            if self.cp is not None:
                self.cp.timers.reset()  # (the DEM's timer on rank 0)
        if checkpoint is not None:
            checkpoint.rearm()  # (the FEM far field's PETSc took SIGTERM over when it started)
        t_loop = self._t_loop = time.perf_counter()
        # the DEM's stepping: the coupling (which steps the DEM), or the DEM alone (on rank 0; the
        # other ranks only take part in the collectives)
        model = self.cp if self.cp is not None else self.sim if self.dem_here else None

        # the pile speeds up from rest over its first sc.ramp D of travel: on one rank the
        # coupling or the DEM takes the ramp's steps itself, spread one continuum (or DEM) step
        # a call
        ramp = (
            SpeedRamp(self.pile, (0.0, 0.0, -1.0), sc.velocity, self.t_jack0, t_ramp)
            if self.dem_here
            else None
        )
        ramps_itself = self.comm.size == 1

        def advance(k):
            m = 1
            ramping = False
            if self.dem_here:
                ramping = ramp.apply(self.sim.time)
                if not ramping or ramps_itself:
                    m = every - k % every  # straight on to the next record
            m = self.comm.bcast(m if self.rank0 else None, root=0)
            # (stops early, at the end of a coupled step, if the DEM step is outgrown)
            if self.cp is not None:
                m = model.step(
                    m,
                    until=lambda: self.sim.outgrown is not None,
                    ramp=ramp if ramping and ramps_itself else None,
                )
            elif model is not None:
                m = model.step(m, ramp=ramp if ramping and ramps_itself else None)
            # (from rank 0: the ranks without DEM keep the same count)
            outgrown = self._from_root(lambda: self.sim.outgrown)
            if outgrown:
                self._stop_outgrown(outgrown, checkpoint, k + m, n_sub, case_state, bar)
            if bar is not None:
                bar.update(n_sub * m)
            return m

        def record(k):
            done = None
            ce = 0.0
            if self.cont is not None:
                e = self.cont.energy()  # collective
                ce = e["kinetic"] + e["strain"]
            if self.dem_here:
                t0 = time.perf_counter()
                row = self.record(ce)
                done = row["shoulder_depth_D"] >= sc.depth or (
                    max_steps is not None and k * n_sub >= max_steps
                )
                if callback:  # (spread: on every rank, which may gather the scene)
                    callback(self, row)
                self.sim.timers["output"] += time.perf_counter() - t0
            done = self.comm.bcast(done, root=0)
            self._k, self.finished = k, bool(done)
            return done

        offer = (
            None
            if checkpoint is None
            else (lambda k: self._offer(checkpoint, k * n_sub, case_state))
        )
        run_records(advance, record, every, k, offer)
        if bar is not None:
            bar.close()
        self.t_jack = time.perf_counter() - t_loop
        self._jack_done += self.t_jack
        self._t_loop = None
        self.wall = time.perf_counter() - self.t_start
        return self.rows

    def jacking_s(self):
        """The wall time spent jacking so far, over every process this run was resumed in (s;
        up to each one's last checkpoint); None when it was resumed from a checkpoint that did
        not keep it (saved before 2026-12-25)."""
        if self.jack_before is None:
            return None
        now = time.perf_counter() - self._t_loop if self._t_loop is not None else 0.0
        return self.jack_before + self._jack_done + now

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
            where = (
                f"checkpoint written to {checkpoint.path}; run the same command with --resume to "
                "go on with the step re-derived"
            )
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
        (interpolated), or at the deepest point reached; returns (force, depth)."""
        return force_at(self.rows, depth_D)

    def mean_force(self, lo_D=0.0, hi_D=1.0, column="F_total_N"):
        """Mean of a history column over shoulder depths lo_D..hi_D (D;
        ``pile_record.mean_force``)."""
        return mean_force(self.rows, lo_D, hi_D, column)

    def cavity_check(self, strength, lo_D=0.5, hi_D=1.0):
        """The tip resistance q_b = F_tip / (pi D^2 / 4), averaged over shoulder depths
        lo_D..hi_D (D), against Vesic's spherical cavity-expansion estimate from this rock's
        own c and phi (``strength``, from ``Calibration.strength``) and G = E / (2 (1 + nu)) of the
        small-strain test, at the in-situ mean stress p0 with no plastic compaction (which
        would lower the estimate). Rank 0. Returns a dict (Pa)."""
        from .cavity import cavity_tip_resistance

        el = self.elastic or self.calibration.far_field()
        G = el["E"] / (2.0 * (1.0 + el["nu"]))
        est, I_rr = cavity_tip_resistance(
            strength["c_Pa"], math.radians(strength["phi_deg"]), G, self.scene.p0
        )
        q_b = self.mean_force(lo_D, hi_D, column="q_b_Pa")
        return {
            "q_b_measured_Pa": q_b,
            "over_shoulder_depth_D": [lo_D, min(hi_D, self.rows[-1]["shoulder_depth_D"])],
            "q_b_cavity_Pa": est,
            "rigidity_index": I_rr,
            "G_Pa": G,
            "c_Pa": strength["c_Pa"],
            "phi_deg": strength["phi_deg"],
            "ratio": q_b / est,
        }

    def energy(self):
        """Energy closure (collective): created / pile work, and the pieces (J)."""
        # the scale: the work done on the rock by walls
        # (the pile; a chamber servo) and the surcharge
        dem = self.sim.energy_balance() if self.dem_here else None
        work = (
            (dem["work_walls"], dem["work_walls"] + dem["work_external"])
            if dem is not None
            else None
        )
        if self.cp is not None:
            bal = self.cp.energy_balance()
            work = self.comm.bcast(work, root=0)
            return {
                "created_J": bal["created"],
                "pile_work_J": work[0],
                "boundary_work_J": work[1],
                "relative": bal["created"] / max(work[1], 1e-300),
                "continuum_J": bal["continuum_energy"],
                "interface_work_J": bal["interface_work"],
            }
        if not self.rank0:
            return None
        return {
            "created_J": dem["created"],
            "pile_work_J": work[0],
            "boundary_work_J": work[1],
            "relative": dem["created"] / max(work[1], 1e-300),
        }

    def timers(self):
        """Wall time by phase (s) on this rank: the DEM's, the continuum's and the coupling's
        (one femdem.timing.Timer; on ranks other than 0 only the continuum and exchange, unless
        the DEM is spread)."""
        if self.dem_here:
            return dict(self.sim.timers)
        return dict(self.cp.timers) if self.cp is not None else {}
