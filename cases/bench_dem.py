"""Benchmark: the LIGGGHTS box scene (shared/peers/liggghts_box.in) in femdem and, where the
`liggghts` binary is installed, in LIGGGHTS on the same machine (on its best of one and two
MPI ranks, the two on a 2 x 1 x 1 processor grid across the lattice, taking turns with
femdem's runs).

3000 steps to let the lattice collapse, then 2000 timed steps, as in the deck. Prints as its
last line `particle-steps/s: <femdem> liggghts: <peer> ratio: <femdem/peer>` and writes
results/bench_dem/summary.json, bench_dem.csv (one row per run or size) and bench_dem.png (the
figures as bars). Repeats the timed part --repeats times and quotes medians.

--sizes: the deck's lattice cut to 64, 512 and 4,096 grains (the box walls one spacing beyond
it), in femdem and in LIGGGHTS (the same deck with the smaller lattice region), microseconds
per step of the timed 2000 steps; last line `sizes us/step femdem: <a> <b> <c> liggghts: <a> <b>
<c>`.

--bonded: a Maastricht calcarenite cube (S = 2, 2 mm side, porosity 0.52) with its bonds,
consolidated to 100 kPa, against the linear law with far field on the same grains and the
same list (stiffness scaled down so the grains stay put and the pairs stay the same); pair
updates per second of each and the cost ratio of the pair phase; last line
`bonded pairs/s: <x> linear: <y> cost ratio: <r>`.

--mpi-scaling (under `mpirun -n 2`): the deck on one rank and one thread (the plain
Simulation) and spread over the ranks (DistributedSimulation, one thread each), the same
steps, alternating with k whole decks run at once, one per rank (what the machine gives k busy
cores: its ceiling); particle-steps/s of each (medians), the parallel efficiency (rate on k
ranks / (k x rate on one)) and the same against the ceiling,
the ghost shell's messages and bytes per step per rank, and the largest difference between the
two runs' final positions (relative to the box); last line
`mpi scaling: 1 rank <ps/s> 2 ranks <ps/s> efficiency <e> max difference <d>`.

--floor: what this design's step costs on one core, per particle-step, against the budget that
2.0x LIGGGHTS leaves (its best of one and two ranks, the same run; the machine's cores shared
out evenly). The settled deck (one thread) is stepped from one saved state with the deck's
law and again with the law cut to its normal spring-dashpot (no tangential spring, friction
or energies: what the kinematics, the list and the force records cost alone), the two taking
turns; each phase in ns per particle-step. Beside it, the memory limit: one core's
bandwidth by a STREAM triad (a = b + s c over three 128 MiB arrays, best of the repeats, 24
bytes an element as STREAM counts them) run in the same process, and the bytes the step
would move per particle if every array its kernels touch were streamed once (a lower bound:
the neighbours' gathers and the caches' write-allocates are not counted); their quotient is
the step's time at the memory limit. Last line
`floor ns/particle-step: law <a> normal only <b> budget for 2x liggghts <c> memory limit <m> (<GB/s>
GB/s, <B> B)`.
"""

import os
import resource
import statistics
import time

import numba
from mpi4py import MPI

from femdem.io.arguments import count, fits_in_memory
from femdem.io.cache import cache_folder
from femdem.io.case import Case
from femdem.io.history import append_benchmark, write_summary
from femdem.problems.element_tests import GRAIN_BYTES
from femdem.reference import liggghts_box as box

case = Case("bench_dem", __doc__.splitlines()[0], comm=MPI.COMM_WORLD)
case.parser.add_argument(
    "--nxy", type=count(2), default=38, help="lattice points per side (38: the deck)"
)
case.parser.add_argument("--nz", type=count(2), default=32, help="lattice layers (32: the deck)")
case.parser.add_argument(
    "--repeats", type=count(1, 100), default=3, help="timed repetitions (median quoted)"
)
case.parser.add_argument("--no-peer", action="store_true", help="skip LIGGGHTS")
case.parser.add_argument(
    "--threads",
    type=count(1, numba.config.NUMBA_NUM_THREADS),
    default=None,
    help="Numba threads (default: all cores)",
)
case.parser.add_argument(
    "--sizes", action="store_true", help="64, 512 and 4,096 grains against LIGGGHTS"
)
case.parser.add_argument(
    "--bonded",
    action="store_true",
    help="the bonded law against the linear one on a calcarenite sample",
)
case.parser.add_argument(
    "--samples",
    default=cache_folder("samples"),
    help="folder that caches generated samples (--bonded)",
)
case.parser.add_argument(
    "--mpi-scaling",
    action="store_true",
    help="one rank against all the ranks of mpirun, one thread each",
)
case.parser.add_argument(
    "--floor",
    action="store_true",
    help="one core's cost per particle-step, phase by phase, "
    "with the deck's law and with its normal force alone, against 2x LIGGGHTS' budget",
)
case.parser.add_argument(
    "--smoke", action="store_true", help="the smallest run (a 6 x 6 x 5 lattice, one repeat)"
)
case.parser.add_argument(
    "--log",
    default="docs/results/benchmarks.csv",
    help="the benchmarks' history CSV the default deck's run appends to (default "
    "docs/results/benchmarks.csv, where that folder exists; '' for none)",
)
args = case.parse()
if args.smoke:
    args.nxy, args.nz, args.repeats = 6, 5, 1
ok, memory = fits_in_memory(args.nxy**2 * args.nz, GRAIN_BYTES)
if not ok:
    case.parser.error(
        f"--nxy {args.nxy} --nz {args.nz} make {args.nxy**2 * args.nz:.3g} grains, over half of "
        "this "
        f"machine's {memory / 2**30:.3g} GiB at {GRAIN_BYTES} B a grain; give a smaller lattice."
    )


def time_steps(nxy, nz, settle=3000, timed=2000):
    """Seconds per step of the timed steps of the deck at an nxy x nxy x nz lattice, and the sim."""
    sim = box.build(nxy, nz, threads=args.threads)
    sim.run(settle)
    sim.reset_timers()
    t0 = time.perf_counter()
    sim.run(timed)
    return (time.perf_counter() - t0) / timed, sim


def liggghts_runs(deck):
    """The full deck in LIGGGHTS on one and on two MPI ranks (``run_liggghts``' results; none
    where the binary is missing). The two split across the lattice: its default grid cuts the
    tall box along z and leaves all the grains on one rank."""
    runs = [box.run_liggghts(deck, nprocs=1), box.run_liggghts(deck, nprocs=2, grid=(2, 1, 1))]
    return [r for r in runs if r is not None]


def write_figures(rows, columns, labels, ylabel, title, line=None):
    """bench_dem.csv (one row per entry of ``rows``) and bench_dem.png: grouped bars of
    ``columns`` (None values left out) for each row, labelled by ``labels``; ``line`` = (value,
    label) adds a dashed level across them."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from femdem.io.history import History

    hist = History(case.path("bench_dem.csv"))
    for row in rows:
        hist.record(
            **{
                k: (v if v is not None else float("nan"))
                for k, v in row.items()
                if isinstance(v, (int, float)) or v is None
            }
        )
    hist.close()
    fig, ax = plt.subplots(figsize=(6, 4))
    width = 0.8 / len(columns)
    for q, col in enumerate(columns):
        xs = [i + q * width for i, row in enumerate(rows) if row.get(col) is not None]
        ax.bar(
            xs,
            [row[col] for row in rows if row.get(col) is not None],
            width,
            label=col.split("_")[0],
        )
    if line is not None:
        ax.axhline(line[0], color="k", ls="--", lw=1, label=line[1])
    ax.set_xticks([i + 0.4 - width / 2 for i in range(len(rows))], labels)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    if len(columns) > 1 or line is not None:
        ax.legend()
    fig.tight_layout()
    fig.savefig(case.path("bench_dem.png"), dpi=120)


def pair_phase(sim, steps, repeats):
    """Median seconds per step of the pair phase and of the whole step over ``repeats`` runs."""
    sim.run(200)
    pairs, whole = [], []
    for _ in range(repeats):
        sim.reset_timers()
        t0 = time.perf_counter()
        sim.run(steps)
        whole.append((time.perf_counter() - t0) / steps)
        pairs.append(sim.timers["pairs"] / steps)
    return statistics.median(pairs), statistics.median(whole)


if args.bonded:
    if case.rank == 0:
        import numba

        from femdem.dem import LinearLaw, Particles, Plane, Simulation
        from femdem.dem.softrock import SoftRock
        from femdem.numba_setup import configure
        from femdem.problems.element_tests import TriaxialCell, rock_sample

        if args.threads:  # (process-wide: the cell's Simulation and the linear one both take it)
            configure(threads=args.threads)
        rock = SoftRock().upscaled(2.0)
        side = 1.0e-3 if args.smoke else 2.0e-3
        steps = 200 if args.smoke else 2000
        cell = TriaxialCell(rock_sample(rock, [side] * 3, 0.52, 0, args.samples), rock)
        cell.consolidate(1e5)
        bonded = cell.sim
        walls = [Plane(w.point, w.normal, material=w.material, name=w.name) for w in cell.walls]
        # the linear law on the same grains: 1e-6 of the stiffness, so nothing moves in the
        # timed steps and both laws see the same pairs, on the same threads (the bonded law
        # threads from 200 grains, the linear one from 2,000: left to each, the ratio would
        # compare two threads with one)
        linear = Simulation(
            Particles(bonded.p.x, bonded.p.r, density=rock.density),
            LinearLaw(
                E_mod=1e-6 * rock.E_mod,
                kappa=rock.kappa,
                mu=rock.mu,
                g_a=cell.law.interaction_range,
            ),
            walls,
            local_damping=0.7,
            dt=bonded.dt,
            initial_wall_overlap=1.0,
            parallel=bonded.parallel,
        )
        rows = {}
        for name, sim in (("bonded", bonded), ("linear", linear)):
            per_pair_step, per_step = pair_phase(sim, steps, args.repeats)
            rows[name] = {
                "listed_pairs": int(sim.nbr.size),
                "active_pairs": int(sim.active_pairs),
                "pair_phase_s_per_step": per_pair_step,
                "step_s": per_step,
                "pair_updates_per_s": sim.nbr.size / per_pair_step,
                "particle_steps_per_s": sim.p.n / per_step,
            }
            case.print(
                f"{name:7s}: {sim.p.n} grains, {sim.nbr.size} listed pairs ({sim.active_pairs} "
                "active), "
                f"pairs {1e6 * per_pair_step:.0f} us/step = {rows[name]['pair_updates_per_s']:.3g} "
                "pair updates/s, "
                f"whole step {1e6 * per_step:.0f} us"
            )
        ratio = rows["bonded"]["pair_phase_s_per_step"] / rows["linear"]["pair_phase_s_per_step"]
        write_figures(
            [{"law": q, **rows[name]} for q, name in enumerate(("bonded", "linear"))],
            ["pair_updates_per_s"],
            ["bonded", "linear"],
            "listed pair updates / s",
            f"pair phase on a calcarenite sample ({bonded.p.n} grains)",
        )
        write_summary(
            case.path("summary.json"),
            {
                **rows,
                "intact_bonds": int(bonded.intact_bonds()),
                "pair_cost_ratio": ratio,
                "numba_threads": numba.get_num_threads(),
                "timing_s": dict(bonded.timers),
            },
        )
        case.print(
            f"both laws {'threaded' if bonded.parallel else 'serial'}, {numba.get_num_threads()} "
            "thread(s)"
        )
        case.print(
            f"bonded pairs/s: {rows['bonded']['pair_updates_per_s']:.4g} "
            f"linear: {rows['linear']['pair_updates_per_s']:.4g} cost ratio: {ratio:.2f}"
        )
    case.comm.Barrier()
    raise SystemExit(0)

if args.sizes:
    if case.rank == 0:
        lattices = (
            [(2, 2, 2), (3, 3, 3), (4, 4, 4)]
            if args.smoke
            else [(4, 4, 4), (8, 8, 8), (16, 16, 16)]
        )
        deck = None if args.no_peer else box.find_deck()
        rows = []
        for nxy, _, nz in lattices:
            ours = [time_steps(nxy, nz)[0] for _ in range(args.repeats)]
            peer = (
                [box.run_liggghts(deck, n_xy=nxy, n_z=nz) for _ in range(args.repeats)]
                if deck
                else [None]
            )
            theirs = [r["loop_time_s"] / r["steps"] for r in peer if r is not None]
            row = {
                "particles": nxy * nxy * nz,
                "femdem_us_per_step": 1e6 * statistics.median(ours),
                "femdem_runs_us": [1e6 * t for t in ours],
                "liggghts_us_per_step": 1e6 * statistics.median(theirs) if theirs else None,
                "liggghts_runs_us": [1e6 * t for t in theirs],
            }
            if theirs:
                row["ratio_time"] = row["femdem_us_per_step"] / row["liggghts_us_per_step"]
            rows.append(row)
            case.print(
                f"{row['particles']:6d} grains: femdem {row['femdem_us_per_step']:8.1f} us/step"
                + (
                    f"  liggghts {row['liggghts_us_per_step']:8.1f} us/step  time ratio "
                    f"{row['ratio_time']:.2f}"
                    if theirs
                    else "  liggghts n/a"
                )
            )
        import numba

        write_figures(
            rows,
            ["femdem_us_per_step", "liggghts_us_per_step"],
            [str(r["particles"]) for r in rows],
            "time per step [us]",
            "box deck cut to fewer grains",
        )
        write_summary(
            case.path("summary.json"), {"sizes": rows, "numba_threads": numba.get_num_threads()}
        )

        def fmt(k):
            return " ".join(f"{r[k]:.1f}" if r[k] is not None else "n/a" for r in rows)

        case.print(
            f"sizes us/step femdem: {fmt('femdem_us_per_step')} liggghts: "
            f"{fmt('liggghts_us_per_step')}"
        )
    case.comm.Barrier()
    raise SystemExit(0)

if args.floor:
    if case.rank == 0:
        import os
        import pickle

        from numba import njit

        from femdem.dem.laws import linear

        @njit(cache=True, inline="always")
        def normal_only(
            p, Ri, Rj, inv_mi, inv_mj, delta, n0, n1, n2, vn, vt0, vt1, vt2, dt, hist, k
        ):
            """The linear law's normal spring-dashpot alone (N): no tangential force, no
            energies."""
            inv_sum = inv_mi + inv_mj
            meff = 1.0 / inv_sum if inv_sum > 0.0 else 0.0
            return (
                linear.linear_kn(p, Ri, Rj) * delta - p[linear.P_GN] * meff * vn,
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
            )

        settle, timed = (200, 200) if args.smoke else (3000, 2000)
        sim = box.build(args.nxy, args.nz, threads=1, parallel=False)
        sim.run(settle)
        state, n = pickle.dumps(sim), sim.p.n
        phases = ("neighbours", "pairs", "walls", "integrate", "ledger")
        laws = {"law": sim.law.pair_force, "normal only": normal_only}
        runs = {name: [] for name in laws}
        deck = box.find_deck()
        with_peer = not args.no_peer and deck is not None and args.nxy == 38 and args.nz == 32
        peer = []
        for _ in range(args.repeats):
            for name, fn in laws.items():  # the two take turns: both see the machine's same spells
                sim = pickle.loads(state)
                sim.law.pair_force = fn
                sim.run(20)  # (compiled before the clock starts)
                sim.reset_timers()
                t0 = time.perf_counter()
                sim.run(timed)
                wall = time.perf_counter() - t0
                runs[name].append({"step": wall, **{q: sim.timers.get(q, 0.0) for q in phases}})
                if name == "law":
                    listed, touching = sim.nbr.size / n, float(sim.touch.sum()) / n
            if with_peer:
                got = liggghts_runs(deck)
                if got:
                    peer.append(max(r["particle_steps_per_s"] for r in got))
        ns = {
            name: {
                q: 1e9 * statistics.median(r[q] for r in rs) / (timed * n)
                for q in ("step", *phases)
            }
            for name, rs in runs.items()
        }
        from femdem.dem.traffic import step_bytes, triad_bandwidth

        sim = pickle.loads(state)
        moved = step_bytes(sim)
        bandwidth = triad_bandwidth(
            1 << 16 if args.smoke else 1 << 24, repeats=max(args.repeats, 2)
        )
        limit = 1e9 * moved / bandwidth  # ns a particle-step at one core's streaming rate
        cores = os.cpu_count()
        # 2.0x LIGGGHTS' best with femdem on all the cores (its default), as one core's share of
        # a particle-step (femdem's threads taken as scaling perfectly, which favours femdem)
        budget = cores * 1e9 / (2.0 * statistics.median(peer)) if peer else None
        for name, row in ns.items():
            case.print(
                f"{name:11s}: "
                + "  ".join(f"{q} {row[q]:.1f}" for q in ("step", *phases))
                + " ns/particle-step on one core"
            )
        case.print(
            f"per grain (the law's last run): {listed:.2f} listed pairs, {touching:.2f} touching"
        )
        case.print(
            f"memory: triad {bandwidth / 1e9:.2f} GB/s on one core; the step streams at least "
            f"{moved:.0f} B "
            f"a particle: {limit:.1f} ns at that rate, {limit / ns['law']['step']:.2f} of the "
            "law's step"
        )
        if budget:
            case.print(
                f"liggghts best {statistics.median(peer):.4g} particle-steps/s: 2.0x that on "
                f"femdem's {cores} cores "
                f"leaves {budget:.1f} ns of one core a particle-step; the law's step takes "
                f"{ns['law']['step'] / budget:.2f}x "
                "that, its pairs and integration alone "
                f"{(ns['law']['pairs'] + ns['law']['integrate']) / budget:.2f}x"
            )
        write_figures(
            [
                {"law": q, **{f"{p}_ns": ns[name][p] for p in ("step", *phases)}}
                for q, name in enumerate(ns)
            ],
            [f"{p}_ns" for p in ("step", "pairs", "integrate")],
            list(ns),
            "ns of one core per particle-step",
            f"box deck, {n} grains, one thread",
            line=(budget, "2.0x LIGGGHTS' budget") if budget else None,
        )
        write_summary(
            case.path("summary.json"),
            {
                "particles": n,
                "steps_timed": timed,
                "cores": cores,
                "ns_per_particle_step": ns,
                "runs_s": runs,
                "listed_pairs_per_particle": listed,
                "touching_pairs_per_particle": touching,
                "liggghts_best_particle_steps_per_s": peer,
                "budget_ns_for_2x_liggghts": budget,
                "triad_bytes_per_s": bandwidth,
                "step_bytes_per_particle": moved,
                "memory_limit_ns": limit,
            },
        )
        case.print(
            f"floor ns/particle-step: law {ns['law']['step']:.1f} normal only "
            f"{ns['normal only']['step']:.1f} "
            "budget for 2x liggghts "
            + (f"{budget:.1f}" if budget else "n/a")
            + f" memory limit {limit:.1f} ({bandwidth / 1e9:.2f} GB/s, {moved:.0f} B)"
        )
    case.comm.Barrier()
    raise SystemExit(0)

if args.mpi_scaling:
    import numpy as np

    from femdem.numba_setup import configure

    configure(threads=1)
    comm = case.comm
    settle, timed = (200, 200) if args.smoke else (3000, 2000)

    def timed_run(c):
        sim = box.build(args.nxy, args.nz, threads=1, parallel=False, comm=c)
        sim.run(settle)
        sim.reset_timers()
        if c is not None:
            c.Barrier()
        t0 = time.perf_counter()
        sim.run(timed)
        wall = time.perf_counter() - t0
        if c is not None:
            wall = c.allreduce(wall, op=MPI.MAX)
        return sim, wall

    # the machine's speed drifts within minutes (a lone core also runs faster than two busy
    # ones): the three kinds of run alternate, and each ratio is of medians
    box.build(4, 4, threads=1, parallel=False).run(20)  # compiled before timing
    ones, rates, alone = [], [], []
    for _ in range(args.repeats):
        if case.rank == 0:  # one rank, the others asleep
            one, wall = timed_run(None)
            ones.append(one.p.n * timed / wall)
        case.wait()
        dist, wall = timed_run(comm)  # spread over the ranks
        rates.append(dist.n_total * timed / wall)
        case.wait()
        comm.Barrier()  # every rank its own whole deck at once: what the machine gives k busy cores
        lone, wall = timed_run(None)
        alone.append(comm.allreduce(lone.p.n * timed / wall))
        del lone
    one_rate, rate, ceiling = (statistics.median(v) if v else None for v in (ones, rates, alone))
    if case.rank == 0:
        n = one.p.n
        x_one = one.p.x[np.argsort(one.p.ids)]
        case.print(
            f"1 rank x 1 thread: {one_rate:.4g} particle-steps/s (median of {args.repeats}); "
            f"{comm.size} independent decks at once: {ceiling:.4g} in all (the machine's ceiling "
            f"{ceiling / (comm.size * one_rate):.3f} of {comm.size} lone runs)"
        )
    x_k = dist.gathered("x")
    # the ghost shell: what each rank sends per step, 8 bytes a number: positions, velocities
    # and spins of the grains the rank below holds as ghosts, down; forces, torques and contact
    # counts of its own ghosts, back up (and three small sums over all ranks)
    down, up = int(comm.rank > 0), int(comm.rank < comm.size - 1)
    mine = {
        "rank": comm.rank,
        "owned": dist.n_own,
        "ghosts": dist.halo.n_ghosts,
        "messages_per_step": down + up,
        "bytes_per_step": 72 * int(dist.halo.sent.size) * down + 56 * dist.halo.n_ghosts * up,
    }
    per_rank = comm.gather(mine, root=0)
    report = dist.timing_report()
    axis, width = dist.slabs.axis, dist.ghost_width
    if case.rank == 0:
        # the model: grains spread evenly along the slab axis (extent L), so a cut has
        # N w / L grains within the ghost width w above it; an inner rank sends two messages
        # per step (72 B a grain down, 56 B a ghost back) and takes part in three sums
        extent = float(np.ptp(x_k[:, axis]))
        per_cut = dist.n_total * width / extent
        measured = [row["bytes_per_step"] for row in per_rank]
        model = [
            {
                "ranks": k,
                "grains_per_rank": dist.n_total / k,
                "ghosts_per_rank": per_cut,
                "messages_per_step_inner_rank": 2,
                "sums_per_step": 3,
                "bytes_per_step_inner_rank": 128 * per_cut,
                "ghosts_per_owned": k * width / extent,
                "slabs_fit": extent / k >= width,
            }
            for k in (8, 16, 32, 64, 128, 256)
        ]
        eff = rate / (comm.size * one_rate)
        # the decomposition's own loss: the spread run against k whole decks run at once
        eff_machine = rate / ceiling
        diff = float(np.abs(x_k - x_one).max() / box.box_size(args.nxy))
        case.print(report)
        for row in per_rank:
            case.print(
                f"rank {row['rank']}: {row['owned']} grains, {row['ghosts']} ghosts; sends "
                f"{row['messages_per_step']} messages, {row['bytes_per_step']} B per step"
            )
        case.print(
            f"model: {per_cut:.0f} grains within w = {1e3 * width:.3f} mm of a cut (N w / L, L = "
            f"{1e3 * extent:.1f} mm); measured at the cuts: "
            + ", ".join(f"{row['ghosts']}" for row in per_rank[:-1])
        )
        for row in model:
            case.print(
                f"  {row['ranks']:4d} ranks: {row['grains_per_rank']:9.0f} grains, "
                f"{row['ghosts_per_rank']:6.0f} ghosts "
                f"and {row['bytes_per_step_inner_rank'] / 1e3:6.1f} kB in 2 messages per step per "
                "inner rank"
                + ("" if row["slabs_fit"] else " (slabs thinner than w: needs a 3-D split)")
            )
        write_figures(
            [
                {"ranks": 1, "particle_steps_per_s": one_rate},
                {"ranks": comm.size, "particle_steps_per_s": rate},
            ],
            ["particle_steps_per_s"],
            ["1 rank", f"{comm.size} ranks"],
            "particle-steps / s",
            f"box deck, {n} grains, one thread per rank",
        )
        write_summary(
            case.path("summary.json"),
            {
                "particles": n,
                "steps_timed": timed,
                "ranks": comm.size,
                "one_rank_particle_steps_per_s": one_rate,
                "ranks_particle_steps_per_s": rate,
                "ranks_runs": rates,
                "efficiency": eff,
                "one_rank_runs": ones,
                "independent_decks_particle_steps_per_s": ceiling,
                "independent_runs": alone,
                "machine_ceiling": ceiling / (comm.size * one_rate),
                "efficiency_against_ceiling": eff_machine,
                "max_position_difference_relative_to_box": diff,
                "per_rank": per_rank,
                "ghost_width_m": width,
                "slab_axis": axis,
                "extent_m": extent,
                "model_ghosts_per_cut": per_cut,
                "measured_bytes_per_step": measured,
                "model": model,
                "timing_s": dict(dist.timers),
            },
        )
        case.print(
            f"spread over {comm.size} ranks against {comm.size} independent decks at once: "
            f"{eff_machine:.3f}"
        )
        case.print(
            f"mpi scaling: 1 rank {one_rate:.4g} {comm.size} ranks {rate:.4g} efficiency {eff:.3f} "
            f"max difference {diff:.3g}"
        )
    raise SystemExit(0)

if case.rank == 0:
    import numba

    # the peak memory is quoted above the interpreter and the compiled code: compile the
    # stepping variants first on a small deck (both, as the big one may take either)
    for par in (True, False):
        box.build(4, 4, threads=args.threads, parallel=par).run(20)
    deck = box.find_deck()
    full = args.nxy == 38 and args.nz == 32
    with_peer = not args.no_peer and deck is not None and full
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    rates, counts, bytes_pp, peer_runs = [], [], [], []
    # femdem and LIGGGHTS take turns, so both see the same spells of this machine's speed
    for rep in range(args.repeats):
        sim = None  # (one deck in memory at a time)
        per_step, sim = time_steps(args.nxy, args.nz)
        n = sim.p.n
        rates.append(n / per_step)
        counts.append(sim.contact_count())
        bytes_pp.append(sim.state_bytes() / n)
        line = f"run {rep + 1}: {rates[-1]:.3g} particle-steps/s, {counts[-1]} contacts"
        if with_peer:
            by_procs = liggghts_runs(deck)
            if by_procs:
                best = max(by_procs, key=lambda r: r["particle_steps_per_s"])
                peer_runs.append(
                    {**best, "by_procs": {r["procs"]: r["particle_steps_per_s"] for r in by_procs}}
                )
                line += "; liggghts " + ", ".join(
                    f"{r['particle_steps_per_s']:.3g} on {r['procs']} rank(s)" for r in by_procs
                )
        case.print(line)
    femdem_rate = statistics.median(rates)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    case.print(sim.timing_report())

    peer = None
    if peer_runs:
        peer = dict(peer_runs[0])
        peer["particle_steps_per_s"] = statistics.median(
            r["particle_steps_per_s"] for r in peer_runs
        )
        peer["runs_particle_steps_per_s"] = [r["particle_steps_per_s"] for r in peer_runs]
        peer["runs_by_procs"] = [r["by_procs"] for r in peer_runs]
    summary = {
        "particles": n,
        "steps_timed": 2000,
        "numba_threads": numba.get_num_threads(),
        "femdem_particle_steps_per_s": femdem_rate,
        "femdem_runs": rates,
        "femdem_contact_pairs": counts[-1],
        "state_bytes_per_particle": bytes_pp[-1],
        "peak_rss_increase_bytes_per_particle": (rss - rss0) * 1024 / n,
        "timing_s": dict(sim.timers),
        "liggghts": peer,
    }
    if peer:
        summary["ratio"] = femdem_rate / peer["particle_steps_per_s"]
        summary["contact_count_difference"] = (counts[-1] - peer["contact_pairs"]) / peer[
            "contact_pairs"
        ]
    write_figures(
        [
            {
                "run": q,
                "femdem_particle_steps_per_s": r,
                "liggghts_particle_steps_per_s": (
                    peer["runs_particle_steps_per_s"][q]
                    if peer and q < len(peer["runs_particle_steps_per_s"])
                    else None
                ),
            }
            for q, r in enumerate(rates)
        ],
        ["femdem_particle_steps_per_s", "liggghts_particle_steps_per_s"],
        [f"run {q + 1}" for q in range(len(rates))],
        "particle-steps / s",
        f"box deck, {n} grains",
    )
    write_summary(case.path("summary.json"), summary)
    if (
        args.log
        and not args.smoke
        and (args.nxy, args.nz) == (38, 32)
        and os.path.isdir(os.path.dirname(os.path.abspath(args.log)))
    ):
        append_benchmark(
            args.log,
            "bench_dem",
            {
                "box_deck_particle_steps_per_s": (femdem_rate, "1/s"),
                **(
                    {
                        "liggghts_particle_steps_per_s": (peer["particle_steps_per_s"], "1/s"),
                        "ratio_to_liggghts": (summary["ratio"], "1"),
                    }
                    if peer
                    else {}
                ),
            },
            box_deck=femdem_rate,
        )
    case.print(
        f"state memory {bytes_pp[-1]:.0f} B/particle (arrays incl. contacts); "
        f"peak RSS growth {summary['peak_rss_increase_bytes_per_particle']:.0f} B/particle (above "
        "the interpreter and the compiled code)"
    )
    if peer:
        case.print(
            f"contact pairs: femdem {counts[-1]} liggghts {peer['contact_pairs']:.0f} "
            f"({100 * summary['contact_count_difference']:+.2f} %)"
        )
        case.print(
            f"particle-steps/s: {femdem_rate:.4g} liggghts: {peer['particle_steps_per_s']:.4g} "
            f"ratio: {summary['ratio']:.3f}"
        )
    else:
        case.print(f"particle-steps/s: {femdem_rate:.4g} liggghts: n/a ratio: n/a")
case.comm.Barrier()
