"""A cone-ended pile (D = 1 mm) jacked into bonded Maastricht calcarenite: the load-displacement
curve.

The rock near the pile is the soft-rock DEM (bonded grains at porosity 0.52, consolidated to
p0, free surface), the far field an elastic continuum whose E and nu are measured on the same
rock, coupled through an overlap shell (femdem/problems/pile.py says what was chosen and why).
The pile is jacked at a constant rate after a short ramp until its cone shoulder is --depth D
below the surface; forces are for the full pile (a sector's times 360 / angle).

Run:   .venv/bin/mpirun -n 2 .venv/bin/python cases/pile.py [--continuum fem|fdm] [--compare]
[--all-dem] Writes results/pile/<run>/: history.csv, summary.json, pile.png (load-displacement),
slice.png (a vertical slice through the axis: grain displacement and broken bonds), particles.pvd
and the continuum's ParaView file. The last line gives F(1D), the total force when the shoulder is
one diameter below the initial surface (or at the deepest point reached).
With --checkpoint-every N each run is saved to results/pile/<run>/checkpoint.pkl every N DEM
steps (at the next history row) and on SIGTERM or Ctrl-C, which then stop it; the same command
with --resume continues it bit for bit (a finished run of --compare / --all-dem is not redone);
with --spread-dem each rank saves its part beside it (checkpoint.pkl.<set>.rank<r>of<k>), and the
run resumes on as many ranks.
"""

import dataclasses
import os
import re

import numpy as np
from mpi4py import MPI

from femdem.errors import InputError, StepOutgrownError
from femdem.io.arguments import count, grade_spec, number, positive
from femdem.io.cache import cache_folder
from femdem.io.case import Case
from femdem.io.history import History, write_summary
from femdem.io.vtk import ParticleSeries
from femdem.problems.calibration import Calibration
from femdem.problems.pile import PAPER, SMOKE, SMOKE_GRADED, STEADY_D, PileRun, PileScene

# the arguments' ranges (argparse refuses a value outside them by the flag's name); the scene's
# relations between them are PileScene.check's
SCALE = number(
    float, lo=0.25, hi=20.0, hint="the paper's S is 1; the sample's grains are checked next"
)
RATE = number(float, lo=1e-3, hi=100.0, hint="at 1e-3 m/s the default pile takes days")
P0 = positive(hi=50e6, hint="the rock crushes at some 7 MPa isotropic")
NU = number(float, lo=-1.0, hi=0.5, lo_open=True, hi_open=True)
case = Case("pile", __doc__.splitlines()[0], comm=MPI.COMM_WORLD)
P = case.parser
P.add_argument(
    "--preset",
    choices=["paper"],
    default=None,
    help="paper: the paper's scene (S = 1, a 3 D x 8 D zone in a 15 D x 20 D chamber, 5 D deep at "
    "1 m/s; "
    "about 5 h on a 2-core machine: use --checkpoint-every); the flags below override its values",
)
P.add_argument("--continuum", choices=["fem", "fdm"], default="fem", help="far-field back-end")
P.add_argument(
    "--handshake", choices=["layer", "bridging"], default="layer", help="coupling handshake"
)
P.add_argument("--scale", type=SCALE, default=None, help="particle upscaling S (default 2)")
P.add_argument(
    "--grade",
    type=grade_spec(SCALE, positive(hi=100.0)),
    default=None,
    metavar="S_MIN:S_MAX[:R_FINE]",
    help="a graded DEM zone: grains at S_MIN within R_FINE D of the axis (default 1.5; 1.0 with "
    "--smoke), S_MAX beyond a transition of 2 coarse grains (1 with --smoke); sets S, so no "
    "--scale",
)
P.add_argument(
    "--sector",
    type=number(float),
    default=None,
    help="sector angle, degrees: 90, 180 or 360 (default 90)",
)
P.add_argument(
    "--depth",
    type=positive(hi=50.0),
    default=None,
    help="final shoulder depth below the surface, D (default 1)",
)
P.add_argument("--rate", type=RATE, default=None, help="jacking velocity, m/s (default 0.5)")
P.add_argument(
    "--dem-radius", type=positive(hi=100.0), default=None, help="DEM zone radius, D (default 2)"
)
P.add_argument(
    "--sample-radius",
    type=number(float, lo=0.0, hi=100.0),
    default=None,
    help="carve the DEM zone from a box sample of this radius, D (default: the zone's own), so "
    "that zones of several radii share the grains near the pile",
)
P.add_argument(
    "--sample-depth",
    type=number(float, lo=0.0, hi=100.0),
    default=None,
    help="depth of that box sample, D (default: the zone's own)",
)
P.add_argument(
    "--dem-depth", type=positive(hi=100.0), default=None, help="DEM zone depth, D (default 3.5)"
)
P.add_argument(
    "--chamber-radius",
    type=positive(hi=1000.0),
    default=None,
    help="chamber radius, D (default 15)",
)
P.add_argument(
    "--chamber-height",
    type=positive(hi=1000.0),
    default=None,
    help="chamber height, D (default 15)",
)
P.add_argument("--p0", type=P0, default=None, help="in-situ stress, Pa (default 1e5)")
P.add_argument(
    "--surcharge",
    type=number(float, lo=0.0, hi=50e6),
    default=None,
    help="dead load on the DEM zone's top surface, Pa (default 0: free surface; the far field's "
    "top keeps p0)",
)
P.add_argument(
    "--outer",
    choices=["fixed", "stress"],
    default=None,
    help="chamber's outer boundary: radially fixed (default) or at constant radial stress p0",
)
P.add_argument(
    "--far-E",
    type=number(float, lo=0.0, hi=1e12, hint="0: measured on the rock"),
    default=None,
    help="the far field's Young's modulus, Pa (default: measured on the rock by small-strain "
    "tests)",
)
P.add_argument(
    "--far-nu", type=NU, default=None, help="the far field's Poisson's ratio with --far-E"
)
P.add_argument(
    "--pile-E",
    type=positive(hi=1e13),
    default=None,
    help="pile-grain contact modulus, Pa (default 2.5e9)",
)
P.add_argument(
    "--n-sub",
    type=count(1, 100_000),
    default=None,
    help="DEM steps per continuum step (default: the largest the continuum's stable step "
    "allows; 1 with the bridging handshake, whose tie is exact at every DEM step: sub-cycled it "
    "gave the smoke pile a 4 %% lower force, docs/coupling.md)",
)
P.add_argument(
    "--mass-scaling",
    type=number(float, 0.0, 100.0),
    default=None,
    help="layer handshake: cap the shell's contact springs' frequency at this multiple of the "
    "far field's own by raising the lumped mass of the light far-field nodes under the shell "
    "(selective mass scaling, its added kg in the summary; 0: none; default 1.5, the paper "
    "preset 0: docs/coupling.md)",
)
P.add_argument("--seed", type=count(0), default=0)
P.add_argument(
    "--nudge",
    type=count(0, 1000),
    default=0,
    help="move every grain's coordinates this many ulps up once the rock is consolidated: a "
    "roundoff twin of the same --seed, whose spread against the run without it is the noise "
    "floor (default 0)",
)
P.add_argument(
    "--spread-dem",
    action="store_true",
    help="consolidate the rock on rank 0, then jack with the DEM spread over all the ranks",
)
P.add_argument(
    "--layout",
    choices=["rank0", "split"],
    default="rank0",
    help="under mpirun: the whole pile on rank 0 with every core as a DEM thread, the other ranks "
    "asleep "
    "(rank0, the default: the fastest measured), or the DEM on rank 0 and the far field split over "
    "the ranks (split; implied by --spread-dem)",
)
P.add_argument(
    "--step-bound",
    choices=["eigen", "gershgorin"],
    default=None,
    help="the DEM's stable step: Gershgorin's bound on the contact network (default) or its "
    "largest "
    "eigenvalue (eigen: a 1.9x step on the default rock, stable, but the smoke pile's mean force "
    "came 10 %% lower at it than at the default step; docs/performance.md)",
)
P.add_argument("--compare", action="store_true", help="both back-ends on the same sample, one plot")
P.add_argument(
    "--all-dem",
    action="store_true",
    help="also the same scene with the DEM filling the chamber (the chamber then defaults to "
    "2 x dem-radius by 1.7 x dem-depth), coupled against all-DEM",
)
P.add_argument(
    "--records", type=count(2, 100_000), default=200, help="history rows along the curve"
)
P.add_argument(
    "--frames",
    type=count(0, 1000),
    default=5,
    help="ParaView snapshots of the grains along the run",
)
P.add_argument(
    "--samples", default=cache_folder("samples"), help="folder that caches generated samples"
)
P.add_argument(
    "--no-cavity",
    action="store_true",
    help="skip the tip-resistance check against cavity expansion (triaxial tests of the rock, "
    "cached)",
)
P.add_argument(
    "--smoke",
    action="store_true",
    help="the smallest run (under a minute of jacking; the tests use it)",
)
case.add_checkpoint_options()
args = case.parse()

over = {
    k: v
    for k, v in dict(
        scale=args.scale,
        sector=args.sector,
        depth=args.depth,
        velocity=args.rate,
        dem_radius=args.dem_radius,
        dem_depth=args.dem_depth,
        sample_radius=args.sample_radius,
        sample_depth=args.sample_depth,
        p0=args.p0,
        chamber_radius=args.chamber_radius,
        chamber_height=args.chamber_height,
        n_sub=args.n_sub,
        mass_scaling=args.mass_scaling,
        surcharge=args.surcharge,
        outer=args.outer,
        far_E=args.far_E,
        far_nu=args.far_nu,
        step_bound=args.step_bound,
        pile_E=args.pile_E,
    ).items()
    if v is not None
}
if args.grade is not None:
    if args.scale is not None:
        case.parser.error(
            "--grade sets S (its S_MIN): give --grade S_MIN:S_MAX or --scale, not both"
        )
    s_min, s_max, r_fine = args.grade
    over.update(scale=s_min, grade_ratio=s_max / s_min)
    if r_fine is not None:
        over.update(grade_fine=r_fine)
if args.smoke and args.preset:
    case.parser.error(
        "--smoke and --preset: choose one (the smoke run is the smallest scene, a preset a real "
        "one)"
    )
base = dict(SMOKE) if args.smoke else dict(PAPER) if args.preset == "paper" else {}
if args.smoke and args.grade is not None:
    base.update(SMOKE_GRADED)
if args.all_dem and not args.smoke:
    dr, dd = (
        over.get("dem_radius", PileScene.dem_radius),
        over.get("dem_depth", PileScene.dem_depth),
    )
    base.update(chamber_radius=2.0 * dr, chamber_height=1.7 * dd)
if args.all_dem and args.smoke:
    base.update(chamber_radius=2.6, chamber_height=3.4)
try:
    scene = PileScene(**{**base, **over}, seed=args.seed)
    if args.all_dem and not (scene.sample_radius or scene.sample_depth):
        # both runs carve their rock from the all-DEM chamber's box sample: the same grains
        # round the pile, so the difference is the far field's, not the sample's
        scene = dataclasses.replace(
            scene, sample_radius=scene.chamber_radius, sample_depth=scene.chamber_height
        )
    scene.check(all_dem=False)
except InputError as e:
    # the scene names its fields; the user typed flags
    flags = {
        **{
            f.name: "--" + f.name.replace("_", "-")
            for f in dataclasses.fields(PileScene)
            if f.name.replace("_", "-") in {a.dest.replace("_", "-") for a in P.options}
        },
        "velocity": "--rate",
        "grade_ratio": "--grade",
        "grade_fine": "--grade",
    }
    case.parser.error(
        re.sub(r"'(\w+)'", lambda m: f"'{m[1]}' ({flags[m[1]]})" if m[1] in flags else m[0], str(e))
    )

# a run of more than an hour says so, and how to shorten it, before it starts (then runs)
cost = scene.estimate()
hours = cost["hours"] * (2 if args.compare else 1) + (
    scene.estimate(all_dem=True)["hours"] if args.all_dem else 0.0
)
if hours > 1.0:
    case.print(
        f"pile: this run is estimated at {hours:.1f} h of jacking ({cost['grains']:.3g} grains x "
        f"{cost['steps']:.3g} DEM steps{' per run' if args.compare or args.all_dem else ''}, at "
        f"{PileScene.PARTICLE_STEPS_PER_S:.1g} particle-steps/s, the default pile's rate on a "
        "2-core machine); "
        "to shorten it: a larger --scale, a smaller --depth, a narrower --dem-radius or shallower "
        "--dem-depth, "
        "or a faster --rate (its inertial number must stay under 0.1). Use --checkpoint-every for "
        "a run this long."
    )

# who runs the pile: with --layout rank0 (and no --spread-dem) rank 0 alone, with all the machine's
# cores as DEM threads (a far field of a thousand nodes does not pay for being split, and a rank
# that only waits in MPI's collectives spins a core), the other ranks asleep until it ends
alone = args.layout == "rank0" and not args.spread_dem and case.comm.size > 1
comm = MPI.COMM_SELF if alone else case.comm
if alone:
    # PETSc starts up collectively over all of mpirun's ranks: every rank loads it, the far
    # field's ranks and the sleeping ones alike
    import femdem.continuum.fem  # noqa: F401
if alone and case.rank == 0:
    import numba

    from femdem.numba_setup import configure

    configure(threads=min(numba.config.NUMBA_NUM_THREADS, os.cpu_count() or 1))


def jack(backend, tag):
    """One run; returns (PileRun, run summary) and writes its history, frames and fields."""
    out = case.path(tag)
    if case.rank == 0:
        os.makedirs(out, exist_ok=True)
    ckpt, saved = case.checkpoints(os.path.join(tag, "checkpoint.pkl"), missing_ok=True)
    if saved is not None:
        case.print(
            f"pile: resuming {tag} from {ckpt.path} (shoulder at "
            f"{saved['rows'][-1]['shoulder_depth_D'] if saved['rows'] else 0.0:.3f} D)"
        )
    run = PileRun(
        scene,
        backend=backend,
        handshake=args.handshake,
        comm=comm,
        cache_dir=args.samples,
        log=case.print,
        resume=saved,
        spread_dem=args.spread_dem,
        nudge=args.nudge,
    )
    hist = History(os.path.join(out, "history.csv")) if case.rank == 0 else None
    frames = ParticleSeries(out) if case.rank == 0 else None
    mine = saved["case"] if saved is not None else None
    if run.spread:  # (the start positions by id, gathered: collective)
        x_start = mine["x_start"] if mine else run.sim.gathered("x")
    else:
        x_start = (
            (mine["x_start"] if mine else run.sim.p.x[np.argsort(run.sim.p.ids)].copy())
            if case.rank == 0
            else None
        )
    marks = list(np.linspace(0.0, scene.depth, max(args.frames, 1)))
    nxt = [mine["next_frame"] if mine else 0]
    if case.rank == 0 and mine:
        for row in run.rows:  # the history before the checkpoint
            hist.record(**row)
        frames.entries = list(mine["frames"])

    def on_row(r, row):  # (on rank 0; with the DEM spread, on every rank)
        if case.rank == 0:
            hist.record(**row)
        if nxt[0] < len(marks) and row["shoulder_depth_D"] >= marks[nxt[0]]:
            p = r.sim.scene_particles() if r.spread else r.sim.p
            if case.rank == 0:
                frames.write(r.sim.time, p, {"displacement": p.x - x_start[p.ids]})
            nxt[0] += 1

    def case_state():
        return {"x_start": x_start, "frames": list(frames.entries), "next_frame": nxt[0]}

    try:
        run.run(
            records=args.records,
            callback=on_row,
            progress=not args.quiet,
            checkpoint=ckpt,
            case_state=case_state,
        )
    except StepOutgrownError as e:  # (every rank) the state is saved: say how to go on, and stop
        ckpt.close()
        raise SystemExit(str(e)) from None
    # the finished run, so a resumed --compare / --all-dem does not redo it
    if args.checkpoint_every:
        run.save(ckpt, 0, case_state)  # (collective)
    ckpt.close()
    energy = run.energy()
    spread = run.cp.timers.over_ranks(comm) if run.cp is not None else None  # collective
    if run.cont is not None:
        run.cont.write(os.path.join(out, "continuum.xdmf" if backend == "fem" else "continuum.vtu"))
    # the whole rock (gathered by id when spread: collective) and its broken bonds
    grains = run.sim.scene_particles() if run.spread else run.sim.p if case.rank == 0 else None
    events = run.sim.broken_bonds() if run.spread or case.rank == 0 else None
    if case.rank != 0:
        return run, None
    hist.close()
    F1, at = run.force_at(1.0)
    rows = run.rows
    col = lambda k: np.array([r[k] for r in rows])  # noqa: E731
    timers = run.timers()
    coupling = timers["exchange"] + timers["multipliers"]
    jack = run.jacking_s()
    ov = run.pile_overlap_max()
    summary = {
        "backend": backend or "all-DEM",
        "handshake": args.handshake if backend else None,
        "scene": {**dataclasses.asdict(scene), "grade": scene.grade_summary()},
        "d50_m": scene.d50,
        "rock_elastic": run.elastic,
        # (True: resumed from a checkpoint that did not keep them, so measured again)
        "rock_elastic_remeasured": run.elastic_remeasured,
        **run.info,
        "ranks": comm.size,
        "layout": "rank0" if alone else "split",
        "dem_spread": run.spread,
        "dt_s": run.sim.dt,
        "n_sub": run.cp.n if run.cp else 1,
        # (kg added, kg those nodes had): the selective mass scaling under the shell
        "added_mass_kg": list(run.cp.added_mass) if run.cp and run.cp.added_mass else None,
        "steps": int(run.sim.steps),
        "F_1D_N": F1,
        "F_1D_at_depth_D": at,
        "F_mean_0_1D_N": run.mean_force(0.0, 1.0),
        "F_max_N": float(col("F_total_N").max()),
        "q_b_1D_Pa": float(np.interp(at, col("shoulder_depth_D"), col("q_b_Pa"))),
        "F_tip_final_N": float(col("F_tip_N")[-1]),
        "F_shaft_final_N": float(col("F_shaft_N")[-1]),
        "depth_reached_D": float(col("shoulder_depth_D").max()),
        # a deep run's steady tip resistance and its split, over STEADY_D (None short of its end)
        **(
            {
                "q_b_steady_Pa": run.mean_force(*STEADY_D, column="q_b_Pa"),
                "F_tip_steady_N": run.mean_force(*STEADY_D, column="F_tip_N"),
                "F_shaft_steady_N": run.mean_force(*STEADY_D, column="F_shaft_N"),
                "steady_over_D": list(STEADY_D),
            }
            if col("shoulder_depth_D").max() >= STEADY_D[1]
            else {
                "q_b_steady_Pa": None,
                "F_tip_steady_N": None,
                "F_shaft_steady_N": None,
                "steady_over_D": list(STEADY_D),
            }
        ),
        "inertial_number_median": float(np.median(col("inertial_number")[col("F_tip_N") > 0]))
        if np.any(col("F_tip_N") > 0)
        else None,
        "bonds_broken": int(col("bonds_broken")[-1]),
        "shell_disp_max_d50": float(col("shell_disp_d50").max()),
        "free_grains_in_shell_warning": run.warned_shell,
        "max_pile_overlap_d50": ov,
        "energy": energy,
        "timers_s": timers,
        "timers_over_ranks_s": spread,
        "wall_setup_s": run.t_setup,
        # (over every process of a resumed run; None when its checkpoint did not keep it)
        "wall_jack_s": jack,
        # the run's whole wall time: the processes it was resumed from (up to their last
        # checkpoint) and this one
        "wall_s": run.wall_before + run.wall,
        "wall_s_before_resume": run.wall_before,
        # (the coupling's timers restart in a resumed process: this process's share)
        "coupling_share": coupling / max(run.t_jack, 1e-300),
        "steps_per_s": run.sim.steps / max(jack, 1e-300) if jack is not None else None,
    }
    if not (args.smoke or args.no_cavity):
        strength = Calibration(scene, args.samples).strength()
        summary["rock_strength"] = strength
        # at depth where the run went deep enough, else over the first diameter's second half
        window = STEADY_D if summary["q_b_steady_Pa"] is not None else (0.5, 1.0)
        summary["cavity_check"] = cav = run.cavity_check(strength, *window)
        case.print(
            f"pile: rock c = {cav['c_Pa'] / 1e6:.3g} MPa, phi = {cav['phi_deg']:.1f} deg (triaxial "
            "peaks "
            + ", ".join(f"{q / 1e6:.3g}" for q in strength["q_peak_Pa"])
            + " MPa at confinements "
            + ", ".join(f"{c / 1e6:.3g}" for c in strength["confinements_Pa"])
            + " MPa); tip resistance "
            f"{cav['q_b_measured_Pa'] / 1e6:.3g} MPa against cavity expansion "
            f"{cav['q_b_cavity_Pa'] / 1e6:.3g} MPa: ratio {cav['ratio']:.2f}"
        )
    write_summary(os.path.join(out, "summary.json"), summary)
    slice_png(run, x_start, os.path.join(out, "slice.png"), grains, events)
    case.print(
        f"timing ({backend or 'all-DEM'}, jacking {run.t_jack:.1f} s of {run.wall:.1f} s in this "
        "process, rank 0):\n"
        + run.sim.timers.report(wall=run.t_jack, steps=run.sim.steps, particles=grains.n)
    )
    case.print(
        f"energy: created {energy['created_J']:.3e} J = {energy['relative']:.2e} of the work done "
        "on the rock "
        f"{energy['boundary_work_J']:.3e} J"
    )
    if abs(energy["relative"]) > 1e-3:
        case.print(
            "pile: WARNING the energy books do not close to 1e-3 of the pile work "
            f"({energy['relative']:.2e}): "
            f"the sub-cycled exchange rings (n_sub = {summary['n_sub']}); rerun with a smaller "
            "--n-sub."
        )
    return run, summary


def slice_png(run, x_start, path, p, ev):
    """Grains cut by the vertical plane through the axis at the sector's middle angle (the
    symmetry planes are walls: grains sit one radius off them), coloured by displacement,
    with the broken bonds near that plane and the pile's outline."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = scene.d50
    ids = p.ids
    th = np.radians(0.5 * scene.sector) if scene.sector < 360.0 else 0.0
    e, m = np.array([np.cos(th), np.sin(th), 0.0]), np.array([-np.sin(th), np.cos(th), 0.0])
    along, off = p.x @ e, p.x @ m
    near = (np.abs(off) < p.r) & (along >= -d)  # grains the plane cuts
    u = np.linalg.norm(p.x - x_start[ids], axis=1) / scene.diameter
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import Circle

    fig, ax = plt.subplots(figsize=(5.5, 6))
    # each grain as its cut by the plane: a circle of radius sqrt(r^2 - y^2), in mm
    cut = np.sqrt(p.r[near] ** 2 - off[near] ** 2)
    disks = PatchCollection(
        [Circle((a * 1e3, b * 1e3), c * 1e3) for a, b, c in zip(along[near], p.x[near, 2], cut)],
        cmap="viridis",
        edgecolors="none",
    )
    disks.set_array(u[near])
    disks.set_clim(0.0, float(np.percentile(u[near], 98)) if near.any() else 1.0)
    ax.add_collection(disks)
    fig.colorbar(disks, ax=ax, label="grain displacement / D")
    if ev["x"].size:
        b = np.abs(ev["x"] @ m) < 0.5 * d
        ax.plot(
            (ev["x"][b] @ e) * 1e3, ev["x"][b, 2] * 1e3, "r.", ms=2, alpha=0.7, label="broken bonds"
        )
        ax.legend(loc="lower right")
    tip, h, R = float(run.pile.point[2]), scene.cone_height(), 0.5 * scene.diameter
    top = run.surface0 + 0.3 * scene.diameter  # grains thrown off the free surface are left out
    ax.plot(
        np.array([0, R, R]) * 1e3, np.array([tip, tip + h, max(top, tip + h)]) * 1e3, "k-", lw=2
    )
    ax.set_xlim(-0.5 * d * 1e3, float(np.max(along[near] + p.r[near])) * 1e3 if near.any() else 1.0)
    ax.set_ylim(float(np.min(p.x[:, 2] - p.r)) * 1e3, top * 1e3)
    ax.set_aspect("equal")
    ax.set_xlabel(f"r in the vertical plane at {np.degrees(th):.0f} degrees (mm)")
    ax.set_ylabel("z (mm)")
    ax.set_title(
        f"{run.backend or 'all-DEM'}: shoulder at {run.shoulder_depth() / scene.diameter:.2f} D"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot(runs, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4.5))
    for (label, run), c in zip(runs, ["C0", "C1", "C2"]):
        z = np.array([r["shoulder_depth_D"] for r in run.rows])
        ax.plot(z, [r["F_total_N"] for r in run.rows], "-", color=c, label=f"{label}: total")
        ax.plot(z, [r["F_tip_N"] for r in run.rows], "--", color=c, label=f"{label}: tip")
        ax.plot(z, [r["F_shaft_N"] for r in run.rows], ":", color=c, label=f"{label}: shaft")
    ax.axvline(0.0, color="0.7", lw=0.8)
    ax.set_xlabel("cone shoulder depth below the surface / D")
    ax.set_ylabel("pile force (full pile), N")
    ax.set_title(
        f"D = {scene.diameter * 1e3:g} mm, S = {scene.scale:g}, {scene.sector:g} deg sector, "
        f"v = {scene.velocity:g} m/s"
    )
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if alone and case.rank != 0:  # (asleep till rank 0 is done; a signal is rank 0's to act on)
    from femdem.io.checkpoint import StopGuard

    with StopGuard():
        case.wait()
    raise SystemExit(0)


def main():
    """The runs the options ask for, then their plot, summary and headline (rank 0)."""
    if args.compare:
        runs = [(b, jack(b, b)) for b in ("fem", "fdm")]
    elif args.all_dem:
        runs = [
            (args.continuum, jack(args.continuum, args.continuum)),
            ("all-DEM", jack(None, "all_dem")),
        ]
    else:
        runs = [(args.continuum, jack(args.continuum, args.continuum))]

    if case.rank == 0:
        plot([(label, run) for label, (run, _) in runs], case.path("pile.png"))
        s = {label: summ for label, (_, summ) in runs}
        top = {"runs": s}
        if args.compare:
            f, g = s["fem"]["F_1D_N"], s["fdm"]["F_1D_N"]
            top["difference_percent"] = 100 * (g - f) / f
            fm, gm = s["fem"]["F_mean_0_1D_N"], s["fdm"]["F_mean_0_1D_N"]
            top["mean_force_difference_percent"] = 100 * (gm - fm) / fm
            write_summary(case.path("summary.json"), top)
            case.print(
                f"pile: mean force over the first diameter fem {fm:.4g} N fdm {gm:.4g} N: "
                f"{top['mean_force_difference_percent']:+.2f} %"
            )
            case.print(
                f"pile: F(1D) fem: {f:.4g} N fdm: {g:.4g} N difference: "
                f"{top['difference_percent']:.2f} % "
                f"wall: fem {s['fem']['wall_s']:.0f} s fdm {s['fdm']['wall_s']:.0f} s"
            )
        elif args.all_dem:
            c, a = s[args.continuum], s["all-DEM"]
            top["difference_percent"] = 100 * (c["F_1D_N"] - a["F_1D_N"]) / a["F_1D_N"]
            top["speed_up"] = (
                a["wall_jack_s"] / c["wall_jack_s"]
                if a["wall_jack_s"] and c["wall_jack_s"]
                else None
            )
            top["mean_force_difference_percent"] = (
                100 * (c["F_mean_0_1D_N"] - a["F_mean_0_1D_N"]) / a["F_mean_0_1D_N"]
            )
            write_summary(case.path("summary.json"), top)
            case.print(
                f"pile: mean force over the first diameter coupled {c['F_mean_0_1D_N']:.4g} N "
                "all-DEM "
                f"{a['F_mean_0_1D_N']:.4g} N: {top['mean_force_difference_percent']:+.2f} %"
            )
            case.print(
                f"coupled vs all-DEM: F(1D) difference {top['difference_percent']:.2f} % "
                f"speed-up {top['speed_up']:.2f}"
                if top["speed_up"] is not None
                else "speed-up unknown (a checkpoint without its jacking time)"
            )
        else:
            b = args.continuum
            write_summary(case.path("summary.json"), s[b])
            steady = s[b]["q_b_steady_Pa"]
            case.print(
                f"pile: F(1D) {b}: {s[b]['F_1D_N']:.4g} N wall: {s[b]['wall_s']:.0f} s"
                + (
                    f" q_b({STEADY_D[0]:g}-{STEADY_D[1]:g} D): {steady / 1e6:.4g} MPa"
                    if steady is not None
                    else ""
                )
            )


try:
    main()
finally:
    if alone:
        case.wait()  # (the other ranks sleep until here; also when rank 0 stops after a signal)
