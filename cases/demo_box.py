"""Demo: a box of polydisperse grains settles under gravity, then a platen compresses it.

On one rank the DEM is the plain Simulation; under ``mpirun -n k`` (k > 1) it is spread
over the k ranks (DistributedSimulation, slabs along the box's longest side).
Writes results/demo_box/: history.csv, summary.json, demo_box.png and ParaView files
(particles.pvd). Run:  .venv/bin/mpirun -n 1 .venv/bin/python cases/demo_box.py [--size N]
"""

import math

import numpy as np
from mpi4py import MPI

from femdem.dem import LinearLaw, Particles, Plane, Simulation
from femdem.dem.distributed import DistributedSimulation
from femdem.io.arguments import count, fits_in_memory, number
from femdem.io.case import Case
from femdem.io.history import History, write_summary
from femdem.io.vtk import ParticleSeries
from femdem.problems.element_tests import GRAIN_BYTES

case = Case(
    "demo_box", __doc__.splitlines()[0], smoke={"size": 4, "strain": 0.05}, comm=MPI.COMM_WORLD
)
case.parser.add_argument(
    "--size", type=count(2), default=16, help="grains per box side (N^3 grains)"
)
case.parser.add_argument(
    "--strain",
    type=number(
        float, lo=0.0, hi=0.3, lo_open=True, hint="a bed near porosity 0.4 locks up long before"
    ),
    default=0.08,
    help="platen strain to reach",
)
case.parser.add_argument("--seed", type=count(0), default=1)
args = case.parse()
ok, memory = fits_in_memory(args.size**3, GRAIN_BYTES)
if not ok:
    case.parser.error(
        f"--size {args.size} makes {args.size**3:.3g} grains, over half of this machine's "
        f"{memory / 2**30:.3g} GiB at {GRAIN_BYTES} B a grain; give a smaller --size."
    )
comm, root = case.comm, case.rank == 0

n = args.size
d = 1.0e-3  # largest grain diameter, m
L = n * d * 1.1  # box width, m
law = LinearLaw(E_mod=1.0e8, kappa=1.5, mu=0.5, restitution=0.3)
walls = [
    Plane([0, 0, 0], [1, 0, 0], name="x0"),
    Plane([L, 0, 0], [-1, 0, 0], name="x1"),
    Plane([0, 0, 0], [0, 1, 0], name="y0"),
    Plane([0, L, 0], [0, -1, 0], name="y1"),
    Plane([0, 0, 0], [0, 0, 1], name="floor"),
]
grains = dt = None
if root:
    rng = np.random.default_rng(args.seed)
    g = (np.arange(n) + 0.5) * L / n
    x = np.stack(np.meshgrid(g, g, (np.arange(n) + 0.5) * d * 1.1, indexing="ij"), -1).reshape(
        -1, 3
    )
    x += rng.uniform(-0.02, 0.02, x.shape) * d  # no initial overlaps: spacing >= 1.06 d
    r = rng.uniform(0.4, 0.5, len(x)) * d
    grains = Particles(x, r, density=2650.0)
    # The stable step is set by the contacts of the settled packing, which do not exist yet:
    # take 0.8 of the Gershgorin bound of the smallest grain with 12 neighbours, with the
    # factor (1 + alpha) of the local damping used later (alpha = 0.7).
    m = grains.m.min()
    kn = math.pi * 1.0e8 * r.min() / 2
    dt = 0.8 * 2.0 / math.sqrt(12 * kn * (2 + 2 * math.sqrt(2.5) / 1.5) * (1 + 0.7) / m)
n_grains, volume, z_max, dt = comm.bcast(
    (grains.n, grains.volume(), float(grains.x[:, 2].max()), dt) if root else None, root=0
)


def build(particles, walls, **options):
    """The DEM of the grains ``particles`` (given on rank 0): the plain Simulation on one rank,
    spread over the ranks on more."""
    if comm.size == 1:
        return Simulation(particles, law, walls, **options)
    return DistributedSimulation(comm, particles if root else None, law, walls, **options)


sim = build(grains, walls, gravity=(0, 0, -9.81), dt=dt)
series = ParticleSeries(case.out) if root else None
hist = History(case.path("history.csv")) if root else None
area = L * L


def record(phase, platen=None, z0=None):
    bal = sim.energy_balance()
    sigma = platen.normal_force / area if platen else 0.0
    strain = (z0 - platen.point[2]) / z0 if platen else 0.0
    if root:
        hist.record(
            time=sim.time,
            phase=phase,
            kinetic=bal["kinetic_translation"] + bal["kinetic_rotation"],
            strain_energy=bal["strain"],
            work_gravity=bal["work_gravity"],
            work_walls=bal["work_walls"],
            dissipated=bal["dissipated"],
            balance_error=bal["relative_error"],
            contacts=sim.contact_count(),
            platen_stress=sigma,
            platen_strain=strain,
        )


def snapshot():
    grains_now = sim.scene_particles()  # (collective on a distributed scene)
    if root:
        series.write(sim.time, grains_now)
    return grains_now


# Phase 1: settle under gravity until the kinetic energy is a tiny share of the potential drop.
# Local damping would slow the free fall (it acts on gravity too), so it is switched on
# only once the grains have had time to land.
t_fall = 1.2 * math.sqrt(2 * z_max / 9.81)
settle_steps = 0
case.print(
    f"demo_box: {n_grains} grains on {comm.size} rank(s), dt = {sim.dt:.3g} s (stable bound "
    f"{sim.dt_stable:.3g} s)"
)
for block in range(300):
    sim.run(500)
    settle_steps += 500
    if sim.time > t_fall:
        sim.alpha = 0.7
    record(0)
    if block % 10 == 0:
        snapshot()
    bal = sim.energy_balance()
    if block > 4 and sim.kinetic_energy() < 1e-3 * max(bal["work_gravity"], 1e-30):
        break
settled = snapshot()
tops = settled.x[:, 2] + settled.r
top = float(tops.max())
# the bed surface: a few loose grains stick out above it, so use a high percentile
surface = float(np.percentile(tops, 98))
porosity = 1.0 - volume / (area * surface)
case.print(
    f"settled after {settle_steps} steps (t = {sim.time:.4f} s), bed height {surface * 1e3:.2f} mm "
    f"(highest grain {top * 1e3:.2f} mm), porosity {porosity:.3f}"
)

# Phase 2: a platen comes down at constant speed to the requested strain.
platen = Plane([0, 0, top], [0, 0, -1], name="platen")
sim2 = build(settled, walls + [platen], gravity=(0, 0, -9.81), dt=sim.dt, local_damping=0.7)
sim2.timers, sim2.steps = sim.timers, sim.steps  # one timing table for the whole run
sim = sim2
speed = 0.02  # m/s, slow next to the elastic wave speed so the test is quasi-static
platen.velocity[:] = (0, 0, -speed)
# come down to the bed surface, then compress it by the requested strain
steps = int((top - surface + args.strain * surface) / (speed * sim.dt))
every = max(steps // 100, 1)
for k in range(0, steps, every):
    sim.run(min(every, steps - k))
    record(1, platen, surface)
    if (k // every) % 20 == 0:
        snapshot()
snapshot()
report = sim.timing_report()  # (collective on a distributed scene)
bal = sim.energy_balance()
if root:  # the files, the figure and the headline
    hist.close()

    stress = hist.column("platen_stress")
    strain = hist.column("platen_strain")
    wall = case.elapsed()
    total_steps = settle_steps + steps
    summary = {
        "grains": n_grains,
        "ranks": comm.size,
        "dt_s": sim.dt,
        "stable_dt_s": sim.dt_stable,
        "settle_steps": settle_steps,
        "settled_height_m": surface,
        "highest_grain_m": top,
        "settled_porosity": porosity,
        "platen_peak_stress_Pa": float(stress.max()),
        "platen_final_stress_Pa": float(stress[-1]),
        "platen_final_strain": float(strain[-1]),
        "secant_modulus_Pa": float(stress[-1] / strain[-1]) if strain[-1] > 0 else None,
        "energy_balance_relative_error": bal["relative_error"],
        "wall_time_s": wall,
        "particle_steps_per_s": n_grains * total_steps / wall,
        "timing_s": dict(sim.timers),
    }
    write_summary(case.path("summary.json"), summary)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    ph = hist.column("phase")
    ax[0].plot(strain[ph == 1] * 100, stress[ph == 1] / 1e3, "k-")
    ax[0].set_xlabel("platen strain [%]")
    ax[0].set_ylabel("platen stress [kPa]")
    ax[0].set_title(f"{n_grains} grains, porosity {porosity:.3f}")
    t = hist.column("time")
    for key, lab in [
        ("kinetic", "kinetic"),
        ("strain_energy", "strain"),
        ("work_gravity", "work of gravity"),
        ("work_walls", "work of walls"),
        ("dissipated", "dissipated"),
    ]:
        ax[1].plot(t, hist.column(key) * 1e6, label=lab)
    ax[1].set_xlabel("time [s]")
    ax[1].set_ylabel("energy [uJ]")
    ax[1].legend(fontsize=8)
    ax[1].set_title(f"ledger error {bal['relative_error']:.1e}")
    fig.tight_layout()
    fig.savefig(case.path("demo_box.png"), dpi=120)
    case.print(report)
    case.print(
        f"platen stress at {100 * strain[-1]:.1f} % strain: {stress[-1] / 1e3:.2f} kPa; "
        f"energy balance error {bal['relative_error']:.2e}; results in {case.out}/"
    )
case.wait()
