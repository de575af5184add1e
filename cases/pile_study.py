"""The pile's speed against its error: configurations of the pile over seeds, against a reference.

Each configuration is the reference scene with a few flags of cases/pile.py changed; each runs
on --seeds samples (a seed is a sample: its scatter is the study's noise floor). A run is a
subprocess of cases/pile.py with --checkpoint-every, so a stopped study resumes where it was
(--resume is passed for a run whose checkpoint is there); a run whose summary is already under
--store (committed, by default docs/results/pile/) is not run again, so the study survives a
new machine. After the runs, for every configuration:
- the curves' mean and standard deviation over the seeds, and the mean force in 0.5 D windows;
- its error against the reference: the mean total force over the study window (1-5 D, or as
  deep as the runs went), relative to the reference's, with the reference's own seed scatter
  beside it (an error below that scatter cannot be told from noise);
- its wall time (jacking and set-up), mean over the seeds;
- over 3-5 D, from its runs that went that deep: the mean force and its seed scatter, and the
  steady tip resistance against the cavity-expansion estimate.
Writes <store>/study.md (the table), study.png (error against wall time: the pile's
speed-against-error figure), curves.png (the curves with their seed bands) and, under --out,
summary.json and study.csv. The configurations, in the order a partial study is still worth
reading: the reference (S = 1, 3 D zone, quarter sector, FEM, layer: the paper preset), the
graded zones 1 -> 2 and 1 -> 3 (--grade), uniform S = 1.5 and S = 2, S = 2's roundoff twin
(--nudge 1: every grain moved one ulp once consolidated; its difference from S = 2 on the same
seed is the noise floor, which the table states first), the graded zone 4 D wide
and in a half sector, the pile contact modulus 10 GPa, the rate halved, the FDM far field, the
bridging handshake, and coupled against all-DEM at S = 2 to 3 D (one cases/pile.py --all-dem run
making both on one sample: its error is the coupled run's against the all-DEM one's, over its
own depths, and its speed-up the all-DEM run's wall time over the coupled one's).
--smoke runs the smoke pile as the reference, and beside it its roundoff twin, the FDM far field
and the coupled against all-DEM pair, one seed each.

A run of the paper scene outlasts a session, and a session's machine may not come back: --stash
copies each unfinished run's last checkpoints (compressed) and its history so far into
<store>/<run>/unfinished/<part>/, to be committed; a later study on any machine starts such a
run from there (when --out holds no checkpoint of its own) and removes the folder once the run
is stored.
Run:   .venv/bin/python cases/pile_study.py [--only reference,scale-2] [--seeds 0,1,2]
Table: .venv/bin/python cases/pile_study.py --report (what is stored; runs nothing)
Carry: .venv/bin/python cases/pile_study.py --stash [--only reference] (beside the running study)
"""

import csv
import json
import lzma
import os
import pickle
import shutil
import subprocess
import sys
import time

import numpy as np
from mpi4py import MPI

from femdem.errors import InputError
from femdem.io.arguments import count
from femdem.io.atomic import write_atomically
from femdem.io.case import Case
from femdem.io.history import write_summary
from femdem.problems.cavity import pooled_tip_resistance
from femdem.problems.pile_scene import STEADY_D, mean_over_depth

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
WINDOW = (1.0, 5.0)  # D: the shoulder depths whose mean force the errors compare
BIN = 0.5  # D: the windows of the mean-force table

# name: (the flags of cases/pile.py, what it changes); the reference first
CONFIGS = {
    "reference": (
        ["--preset", "paper"],
        "S = 1, 3 D x 8 D zone, quarter sector, FEM, layer (the paper preset)",
    ),
    "graded-1-2": (
        ["--preset", "paper", "--grade", "1:2"],
        "graded zone: S = 1 within 1.5 D of the axis, S = 2 beyond 1.97 D",
    ),
    "graded-1-3": (
        ["--preset", "paper", "--grade", "1:3"],
        "graded zone: S = 1 within 1.5 D, S = 3 beyond 2.2 D",
    ),
    "scale-1.5": (["--preset", "paper", "--scale", "1.5"], "uniform S = 1.5"),
    "scale-2": (["--preset", "paper", "--scale", "2"], "uniform S = 2"),
    "scale-2-twin": (
        ["--preset", "paper", "--scale", "2", "--nudge", "1"],
        "uniform S = 2, every grain moved one ulp once consolidated: scale-2's roundoff twin",
    ),
    "graded-R4": (
        ["--preset", "paper", "--grade", "1:2", "--dem-radius", "4"],
        "graded zone of radius 3 -> 4 D",
    ),
    "graded-180": (
        ["--preset", "paper", "--grade", "1:2", "--sector", "180"],
        "graded zone, sector 90 -> 180 degrees",
    ),
    "pile-E-10GPa": (
        ["--preset", "paper", "--pile-E", "1e10"],
        "pile contact modulus 2.5 -> 10 GPa",
    ),
    "rate-half": (["--preset", "paper", "--rate", "0.5"], "jacking rate halved"),
    "fdm": (["--preset", "paper", "--continuum", "fdm"], "FDM far field"),
    "bridging": (["--preset", "paper", "--handshake", "bridging"], "bridging handshake"),
    "all-dem": (
        ["--preset", "paper", "--scale", "2", "--depth", "3", "--all-dem"],
        "S = 2 to 3 D, coupled (FEM, layer) against all-DEM on one sample",
    ),
}
# (jacked a third of the smoke pile's depth: the study's machinery, not an answer)
SMOKE_CONFIGS = {
    "reference": (["--smoke", "--depth", "0.05"], "the smoke pile (FEM, layer)"),
    "twin": (
        ["--smoke", "--depth", "0.05", "--nudge", "1"],
        "the smoke pile, every grain moved one ulp: the reference's roundoff twin",
    ),
    "fdm": (["--smoke", "--depth", "0.05", "--continuum", "fdm"], "the smoke pile, FDM far field"),
    "all-dem": (
        ["--smoke", "--depth", "0.05", "--all-dem"],
        "the smoke pile, coupled against all-DEM on one sample",
    ),
}
# a configuration whose one cases/pile.py run makes two (--all-dem): its error is its first
# run's (the coupled one) against its second's on the same sample, over its own depth, not
# against the reference; (the runs' folders under the run's --out, their labels in its summary)
PAIRED = {"all-dem": (("fem", "fem"), ("all_dem", "all-DEM"))}
# a roundoff twin (--nudge): its error is against its partner on the same seeds, and that is the
# noise floor (the spread of runs that differ only in roundoff), not a numerical choice's error
TWINS = {"scale-2-twin": "scale-2", "twin": "reference"}

case = Case("pile_study", __doc__.splitlines()[0], comm=MPI.COMM_WORLD)
case.parser.add_argument(
    "--only", default=None, help="comma-separated configurations (default all, in order)"
)
case.parser.add_argument(
    "--seeds", default=None, help="comma-separated sample seeds (default 0,1,2; with --smoke 0)"
)
case.parser.add_argument(
    "--store",
    default=os.path.join(ROOT, "docs", "results", "pile"),
    help="where each finished run's summary and history are kept (committed), and the study's "
    "table and plots",
)
case.parser.add_argument(
    "--checkpoint-every",
    type=count(1),
    default=50_000,
    help="DEM steps between a run's checkpoints (default 50,000)",
)
case.parser.add_argument(
    "--smoke", action="store_true", help="the smoke pile and its FDM twin, one seed"
)
case.parser.add_argument(
    "--report",
    action="store_true",
    help="run nothing: make the table and plots from the runs already stored (a partial study)",
)
case.parser.add_argument(
    "--stash",
    action="store_true",
    help="run nothing: copy each unfinished run's last checkpoint and history into the store "
    "(<store>/<run>/unfinished/, to commit), so another machine can go on with it",
)
args = case.parse()
configs = SMOKE_CONFIGS if args.smoke else CONFIGS
names = (
    list(configs) if args.only is None else [n.strip() for n in args.only.split(",") if n.strip()]
)
unknown = [n for n in names if n not in configs]
if unknown or not names:
    case.parser.error(
        f"--only: unknown configurations {unknown}; choose from {','.join(configs)}"
        if unknown
        else "--only: name at least one configuration"
    )
seed_list = args.seeds if args.seeds is not None else ("0" if args.smoke else "0,1,2")
try:
    seeds = sorted({int(s) for s in seed_list.split(",") if s.strip()})
except ValueError:
    case.parser.error(f"--seeds: comma-separated integers, got {args.seeds!r}")
if not seeds or min(seeds) < 0:
    case.parser.error(f"--seeds: at least one seed, none negative, got {args.seeds!r}")


def stored(name, seed):
    return os.path.join(args.store, f"{name}_seed{seed}")


def backend_of(name):
    return "fdm" if "fdm" in configs[name][0] else "fem"


def parts_of(name):
    """The folders a configuration's cases/pile.py run writes its runs into."""
    return [f for f, _ in PAIRED[name]] if name in PAIRED else [backend_of(name)]


def read_xz(path):
    with open(path, "rb") as fh:
        return lzma.decompress(fh.read())


def write_xz(path, raw):
    """``raw`` (bytes) lzma-compressed into ``path``, atomically; returns the file's size."""
    return write_atomically(path, lambda out: out.write(lzma.compress(raw, preset=1)))


def stash(name, seed):
    """Copy an unfinished run's last checkpoints (one a cases/pile.py run) and its history so
    far into <store>/<run>/unfinished/<part>/; returns the bytes written (0: nothing to
    stash). Each checkpoint goes as two lzma files: the consolidated rock the run started from
    (start.pkl.xz, the same bytes at every stash, so git keeps it once) and the rest
    (state.pkl.xz)."""
    keep = stored(name, seed)
    if os.path.exists(os.path.join(keep, "summary.json")):
        return 0
    size = 0
    for part in parts_of(name):
        src = os.path.join(case.path(f"{name}_seed{seed}"), part)
        ckpt = os.path.join(src, "checkpoint.pkl")
        if not os.path.exists(ckpt):
            continue
        dst = os.path.join(keep, "unfinished", part)
        # (a checkpoint is renamed into place whole, so this read is never of half a file; the
        # stash's files are written beside and renamed too)
        with open(ckpt, "rb") as fh:
            envelope = pickle.load(fh)
        start = envelope["state"].pop("rock0")
        first = os.path.join(dst, "start.pkl.xz")
        if not os.path.exists(first) or read_xz(first) != start:
            size += write_xz(first, start)
        size += write_xz(os.path.join(dst, "state.pkl.xz"), pickle.dumps(envelope, protocol=5))
        if os.path.exists(os.path.join(src, "history.csv")):
            shutil.copyfile(os.path.join(src, "history.csv"), os.path.join(dst, "history.csv"))
    return size


def unstash(name, seed, out):
    """Lay a run's stashed checkpoints into ``out`` to resume from; True if there was one."""
    found = False
    for part in parts_of(name):
        src = os.path.join(stored(name, seed), "unfinished", part)
        if not os.path.exists(os.path.join(src, "state.pkl.xz")):
            continue
        envelope = pickle.loads(read_xz(os.path.join(src, "state.pkl.xz")))
        envelope["state"]["rock0"] = read_xz(os.path.join(src, "start.pkl.xz"))
        write_atomically(
            os.path.join(out, part, "checkpoint.pkl"),
            lambda fh, e=envelope: pickle.dump(e, fh, protocol=5),
        )
        case.print(
            f"pile_study: {name}, seed {seed}: going on from the stashed checkpoint in {src}"
        )
        found = True
    return found


def run(name, seed):
    """Run one configuration on one seed unless its results are stored; returns its folder."""
    keep = stored(name, seed)
    if os.path.exists(os.path.join(keep, "summary.json")):
        return keep, False
    flags, _ = configs[name]
    out = case.path(f"{name}_seed{seed}")
    parts = parts_of(name)
    resume = any(os.path.exists(os.path.join(out, f, "checkpoint.pkl")) for f in parts) or unstash(
        name, seed, out
    )
    cmd = [
        sys.executable,
        os.path.join(HERE, "pile.py"),
        *flags,
        "--seed",
        str(seed),
        "--out",
        out,
        "--quiet",
        "--checkpoint-every",
        str(args.checkpoint_every),
    ] + (["--resume"] if resume else [])
    case.print(f"pile_study: {name}, seed {seed}: {' '.join(cmd[2:])}")
    # (the run's output goes to a file, not a pipe: a run outlives a study stopped around it,
    # and would die at its next line into a pipe nobody reads)
    os.makedirs(out, exist_ok=True)
    log = os.path.join(out, "pile.log")
    with open(log, "a") as fh:
        fh.write(f"--- {time.strftime('%Y-%m-%d %H:%M:%S')}: {' '.join(cmd[2:])}\n")
        fh.flush()
        res = subprocess.run(cmd, stdout=fh, stderr=subprocess.STDOUT)
    if res.returncode != 0:
        with open(log) as fh:
            tail = fh.read()[-3000:]
        raise InputError(
            f"pile_study: {name} seed {seed} stopped (exit {res.returncode}); its checkpoint is "
            f"kept: run the study again to resume it. The end of its log ({log}):\n{tail}"
        )
    os.makedirs(keep, exist_ok=True)
    shutil.copyfile(os.path.join(out, "summary.json"), os.path.join(keep, "summary.json"))
    for k, f in enumerate(parts):  # the first run's history.csv, a pair's second history_<f>.csv
        shutil.copyfile(
            os.path.join(out, f, "history.csv"),
            os.path.join(keep, "history.csv" if k == 0 else f"history_{f}.csv"),
        )
    shutil.rmtree(os.path.join(keep, "unfinished"), ignore_errors=True)
    return keep, True


def columns(path, *names):
    """The named columns of a history CSV, as arrays."""
    with open(path) as fh:
        rows = list(csv.DictReader(fh))
    return tuple(np.array([float(r[k]) for r in rows]) for k in names)


def curve(path):
    """A history's shoulder depths (D) and total forces (N)."""
    return columns(path, "shoulder_depth_D", "F_total_N")


def tip_and_shaft(path):
    """A history's shoulder depths (D) and its tip and shaft forces (N)."""
    return columns(path, "shoulder_depth_D", "F_tip_N", "F_shaft_N")


def load(folder, name):
    """A stored run: (its summary, z, F, and for a pair the summary, z and F of its second
    run, else None)."""
    with open(os.path.join(folder, "summary.json")) as fh:
        summary = json.load(fh)
    z, F = curve(os.path.join(folder, "history.csv"))
    if name not in PAIRED:
        return summary, z, F, None
    (_, first), (f2, second) = PAIRED[name]
    return (
        summary["runs"][first],
        z,
        F,
        (summary["runs"][second], *curve(os.path.join(folder, f"history_{f2}.csv"))),
    )


def depth_so_far(name, seed):
    """How deep (shoulder, D) an unstored run has gone: its history under --out or its stash's,
    the deeper; None for a stored run or one not begun."""
    if os.path.exists(os.path.join(stored(name, seed), "summary.json")):
        return None
    found = []
    for part in parts_of(name)[:1]:
        for folder in (
            os.path.join(case.path(f"{name}_seed{seed}"), part),
            os.path.join(stored(name, seed), "unfinished", part),
        ):
            path = os.path.join(folder, "history.csv")
            if os.path.exists(path):
                z, _ = curve(path)
                if z.size:
                    found.append(float(z.max()))
    return max(found) if found else None


def work(summary):
    """A run's DEM work in particle-steps (grains x DEM steps): its cost on any machine, where
    the wall time depends on the machine and on what else ran beside it."""
    g, n = summary.get("grains"), summary.get("steps")
    return float(g) * float(n) if g and n else None


def pooled_cavity(summaries):
    """``cavity.pooled_tip_resistance`` over the runs' stored strengths and small-strain G, at
    the scene's p0; None when a summary lacks its strength or cavity check."""
    if not all(sm.get("rock_strength") and sm.get("cavity_check") for sm in summaries):
        return None
    return pooled_tip_resistance(
        [sm["rock_strength"] for sm in summaries],
        [sm["cavity_check"]["G_Pa"] for sm in summaries],
        summaries[0]["scene"]["p0"],
    )


def mean_or_none(values):
    return None if not values or None in values else float(np.mean(values))


def mean_over(z, F, lo, hi):
    """The mean of F over shoulder depths lo..hi (D), interpolated on a uniform grid (None
    where the run did not reach lo)."""
    hi = min(hi, float(z.max()))
    return mean_over_depth(z, F, lo, hi) if hi > lo else None


def twin_against(partner, rs, lo, hi):
    """A roundoff twin's runs ``rs`` against its partner's stored runs of the same seeds: the
    partner's mean force over lo..hi D and its wall time and work as the row's "against", and
    the noise floor itself: per seed, the relative difference of the mean force over lo..hi D
    and of each 0.5 D window's (an empty dict when the partner has none of these seeds)."""
    pairs = []
    for r in rs:
        folder = stored(partner, r["seed"])
        if os.path.exists(os.path.join(folder, "summary.json")):
            pairs.append((r, load(folder, partner)))
    if not pairs:
        return {}
    per_seed = []
    for r, (sm, z, F, _) in pairs:
        top = min(float(r["z"].max()), float(z.max()))
        bins = np.arange(0.0, top - 1e-9, BIN)
        windows = {
            f"{a:g}-{a + BIN:g}": mean_over(r["z"], r["F"], a, a + BIN) / m - 1.0
            for a in bins
            if (m := mean_over(z, F, a, a + BIN))
        }
        steady = {}
        for key, label in (("F_tip_steady_N", "tip"), ("F_shaft_steady_N", "shaft")):
            a, b = r["summary"].get(key), sm.get(key)
            if a is not None and b:
                steady[label] = a / b - 1.0
        per_seed.append(
            {
                "seed": r["seed"],
                # the tip and shaft forces' means over STEADY_D (None short of it)
                "steady_differences": steady,
                "mean_difference": mean_over(r["z"], r["F"], lo, hi) / mean_over(z, F, lo, hi)
                - 1.0,
                "window_differences": windows,
            }
        )
    return {
        "against": partner,
        "against_mean_force_N": float(
            np.mean([mean_over(z, F, lo, hi) for _, (_, z, F, _) in pairs])
        ),
        "against_wall_s": float(np.mean([sm["wall_s"] for _, (sm, *_) in pairs])),
        "against_particle_steps": mean_or_none([work(sm) for _, (sm, *_) in pairs]),
        "noise_floor": per_seed,
    }


if case.rank == 0 and args.stash:
    kept = {(n, s): stash(n, s) for n in names for s in seeds}
    for (n, s), size in kept.items():
        if size:
            case.print(f"pile_study: stashed {n}, seed {s}: {size / 1e6:.1f} MB")
    case.print(
        f"pile study: stashed {sum(1 for v in kept.values() if v)} unfinished run(s) under "
        f"{args.store} ({sum(kept.values()) / 1e6:.1f} MB)"
    )
if case.rank == 0 and not args.stash:
    t0 = time.perf_counter()
    results = {}
    for name in names:
        for seed in seeds:
            if args.report and not os.path.exists(os.path.join(stored(name, seed), "summary.json")):
                continue
            folder, ran = run(name, seed)
            summary, z, F, second = load(folder, name)
            results.setdefault(name, []).append(
                {
                    "seed": seed,
                    "summary": summary,
                    "z": z,
                    "F": F,
                    "parts": tip_and_shaft(os.path.join(folder, "history.csv")),
                    "ran": ran,
                    "second": second,
                }
            )
    if not results:
        case.print(f"pile study: no run of {', '.join(names)} is stored under {args.store} yet")
        sys.exit(0)
    single = [r for n, rs in results.items() if n not in PAIRED for r in rs]
    deepest = min(
        float(r["z"].max()) for r in (single or [r for rs in results.values() for r in rs])
    )

    def window(depth):
        return (WINDOW[0], min(WINDOW[1], depth)) if depth > WINDOW[0] else (0.0, depth)

    lo, hi = window(deepest)
    rows = []
    for name, rs in results.items():
        # a pair's window: as deep as both of its runs went on every seed
        wa, wb = (
            window(min(min(r["z"].max(), r["second"][1].max()) for r in rs))
            if name in PAIRED
            else (lo, hi)
        )
        means = [mean_over(r["z"], r["F"], wa, wb) for r in rs]
        walls = [r["summary"]["wall_s"] for r in rs]
        rows.append(
            {
                "config": name,
                "what": configs[name][1],
                "seeds": [r["seed"] for r in rs],
                "window_D": [float(wa), float(wb)],
                "mean_force_N": float(np.mean(means)),
                "sd_N": float(np.std(means, ddof=1)) if len(means) > 1 else None,
                "wall_s": float(np.mean(walls)),
                "particle_steps": mean_or_none([work(r["summary"]) for r in rs]),
                "grains": rs[0]["summary"].get("grains"),
                "windows": {
                    f"{a:g}-{a + BIN:g}": float(
                        np.mean(
                            [
                                np.nan if m is None else m
                                for m in (mean_over(r["z"], r["F"], a, a + BIN) for r in rs)
                            ]
                        )
                    )
                    for a in np.arange(0.0, deepest, BIN)
                },
            }
        )
        if name in PAIRED:  # against its own second run, on the same seeds and window
            rows[-1]["against"] = PAIRED[name][1][1]
            rows[-1]["against_mean_force_N"] = float(
                np.mean([mean_over(r["second"][1], r["second"][2], wa, wb) for r in rs])
            )
            rows[-1]["against_wall_s"] = float(np.mean([r["second"][0]["wall_s"] for r in rs]))
            rows[-1]["against_particle_steps"] = mean_or_none([work(r["second"][0]) for r in rs])
        # the seed scatter and the steady tip resistance over STEADY_D, from the runs that
        # went that deep (a configuration's scatter by S is what the reader compares)
        deep = [r for r in rs if float(r["z"].max()) >= STEADY_D[1] - 1e-3]
        if name not in PAIRED and deep:
            f = [mean_over(r["z"], r["F"], *STEADY_D) for r in deep]
            qb = [r["summary"].get("q_b_steady_Pa") for r in deep]
            cav = [(r["summary"].get("cavity_check") or {}).get("ratio") for r in deep]
            rows[-1]["steady"] = {
                "over_D": list(STEADY_D),
                "seeds": [r["seed"] for r in deep],
                "mean_force_N": float(np.mean(f)),
                "sd_N": float(np.std(f, ddof=1)) if len(f) > 1 else None,
                "q_b_Pa": mean_or_none(qb),
                "q_b_over_cavity": mean_or_none(cav),
                "pooled": pooled_cavity([r["summary"] for r in deep]),
            }

        if name in TWINS:  # against its partner's stored runs on the same seeds
            rows[-1].update(twin_against(TWINS[name], rs, wa, wb))

    def ratio(a, b):
        return a / b if a is not None and b else None

    ref = next((r for r in rows if r["config"] == "reference"), None)
    for r in rows:
        if r["config"] in TWINS:  # (the same work as its partner: no speed-up to tell)
            r["error"] = (
                r["mean_force_N"] / r["against_mean_force_N"] - 1.0 if "against" in r else None
            )
            r.setdefault("against", TWINS[r["config"]] + " (not stored)")
            r["speed_up"] = r["work_ratio"] = None
            continue
        if "against" in r:
            r["error"] = r["mean_force_N"] / r["against_mean_force_N"] - 1.0
            r["speed_up"] = r["against_wall_s"] / r["wall_s"]
            r["work_ratio"] = ratio(r["against_particle_steps"], r["particle_steps"])
            continue
        r["against"] = "reference"
        r["error"] = (r["mean_force_N"] / ref["mean_force_N"] - 1.0) if ref else None
        r["speed_up"] = (ref["wall_s"] / r["wall_s"]) if ref else None
        r["work_ratio"] = ratio(ref["particle_steps"], r["particle_steps"]) if ref else None
    scatter = (ref["sd_N"] / ref["mean_force_N"]) if ref and ref["sd_N"] else None
    noise = [(r, n) for r in rows for n in r.get("noise_floor", [])]
    floor = max(abs(n["mean_difference"]) for _, n in noise) if noise else None
    noise_text = (
        "The noise floor, from roundoff twins (every grain moved one ulp once consolidated, "
        "`cases/pile.py --nudge 1`, against the run without): "
        + "; ".join(
            f"{r['against']} seed {n['seed']}: the mean force over {lo:g}-{hi:g} D differs by "
            f"{100 * n['mean_difference']:+.1f} %, its 0.5 D windows by up to "
            f"{100 * max(abs(v) for v in w.values()):.1f} % (median "
            f"{100 * float(np.median(np.abs(list(w.values())))):.1f} %)"
            + (
                f"; over {STEADY_D[0]:g}-{STEADY_D[1]:g} D the tip force by "
                f"{100 * n['steady_differences']['tip']:+.1f} % and the shaft's by "
                f"{100 * n['steady_differences']['shaft']:+.1f} %"
                if {"tip", "shaft"} <= set(n.get("steady_differences", {}))
                else ""
            )
            + (
                f", beside {r['against']}'s seed scatter (SD / mean) of "
                f"{100 * p['sd_N'] / p['mean_force_N']:.1f} %"
                if (p := next((q for q in rows if q["config"] == r["against"]), None)) and p["sd_N"]
                else ""
            )
            for r, n in noise
            if (w := n["window_differences"])
        )
        + ". A difference below the floor cannot be told from roundoff."
        if noise
        else "The noise floor: no roundoff twin stored yet (`scale-2-twin`)."
    )
    # the table
    lines = [
        "# The pile study: speed against error",
        "",
        f"Generated by `.venv/bin/python cases/pile_study.py{' --smoke' if args.smoke else ''}`; "
        "do not edit by "
        f"hand. Mean total force over shoulder depths {lo:g}-{hi:g} D (mean over the seeds), its "
        "error against the reference, the wall time of one run (jacking and set-up) and its DEM "
        "work in particle-steps (grains x DEM steps: the cost on any machine; the wall times "
        "also depend on what else ran beside the run on its machine).",
        "",
        "The reference's seed scatter (SD over its seeds / mean): "
        + (
            "%.1f %%" % (100 * scatter)
            if scatter is not None
            else ("one seed: not measured" if ref else "no reference run stored yet")
        )
        + "; an "
        "error below it cannot be told from noise. A configuration of two runs on one sample "
        "(coupled against all-DEM) is compared with its own second run over its own depths "
        "(the window column), and its speed-up is its second run's wall time over its first's.",
        "",
        noise_text,
        "",
        "| configuration | what changes | seeds | window, D | mean force, N | SD, N | error | "
        "against | wall, s | speed-up | particle-steps | cheaper by work |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['config']} | {r['what']} | {len(r['seeds'])} | "
            f"{r['window_D'][0]:g}-{r['window_D'][1]:.3g} | {r['mean_force_N']:.4g} | "
            f"{'%.3g' % r['sd_N'] if r['sd_N'] is not None else '-'} | "
            f"{'%+.1f %%' % (100 * r['error']) if r['error'] is not None else '-'} | "
            f"{r['against']} | {r['wall_s']:.0f} | "
            f"{'%.2f' % r['speed_up'] if r['speed_up'] is not None else '-'} | "
            f"{'%.3g' % r['particle_steps'] if r['particle_steps'] is not None else '-'} | "
            f"{'%.2f' % r['work_ratio'] if r['work_ratio'] is not None else '-'} |"
        )
    steady = [r for r in rows if "steady" in r]
    if steady:
        lines += [
            "",
            f"Over {STEADY_D[0]:g}-{STEADY_D[1]:g} D, from the runs that went that deep: the mean "
            "force and its seed scatter, and the steady tip resistance q_b against the spherical "
            "cavity-expansion estimate from the rock's own triaxials and small-strain G: each "
            "seed's own (the mean of the seeds' ratios), and one from the peaks of every seed's "
            "triaxials in one Mohr-Coulomb fit with the seeds' mean G (pooled).",
            "",
            "| configuration | seeds | mean force, N | SD, N | SD / mean | q_b, MPa | "
            "q_b / cavity expansion | pooled c, MPa | pooled phi, deg | pooled estimate, MPa | "
            "q_b / pooled |",
            "|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for r in steady:
            t = r["steady"]
            lines.append(
                f"| {r['config']} | {len(t['seeds'])} | {t['mean_force_N']:.4g} | "
                f"{'%.3g' % t['sd_N'] if t['sd_N'] is not None else '-'} | "
                f"{'%.1f %%' % (100 * t['sd_N'] / t['mean_force_N']) if t['sd_N'] else '-'} | "
                f"{'%.3g' % (t['q_b_Pa'] / 1e6) if t['q_b_Pa'] is not None else '-'} | "
                f"{'%.2f' % t['q_b_over_cavity'] if t['q_b_over_cavity'] is not None else '-'} | "
                + (
                    f"{pc['c_Pa'] / 1e6:.3g} | {pc['phi_deg']:.1f} | "
                    f"{pc['q_b_cavity_Pa'] / 1e6:.3g} | "
                    f"{'%.2f' % (t['q_b_Pa'] / pc['q_b_cavity_Pa']) if t['q_b_Pa'] else '-'} |"
                    if (pc := t["pooled"]) is not None
                    else "- | - | - | - |"
                )
            )
    unfinished = [
        f"{n} seed {seed} at {depth:.2f} D"
        for n in configs
        for seed in seeds
        if (depth := depth_so_far(n, seed)) is not None
    ]
    if unfinished:
        lines += [
            "",
            "Unfinished (their last checkpoint here or stashed): " + ", ".join(unfinished) + ".",
        ]
    missing = [n for n in configs if n not in results]
    if missing:
        lines += ["", "No run stored yet: " + ", ".join(missing) + "."]
    os.makedirs(args.store, exist_ok=True)
    with open(os.path.join(args.store, "study.md"), "w") as fh:
        fh.write("\n".join(lines) + "\n")
    with open(case.path("study.csv"), "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["config", "seeds", "mean_force_N", "sd_N", "error", "wall_s", "speed_up"])
        for r in rows:
            w.writerow(
                [
                    r["config"],
                    len(r["seeds"]),
                    r["mean_force_N"],
                    r["sd_N"],
                    r["error"],
                    r["wall_s"],
                    r["speed_up"],
                ]
            )
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4.5))
    for r in rows:
        if r["error"] is not None and r["config"] not in TWINS:
            ax.plot(r["wall_s"], 100 * abs(r["error"]), "o")
            ax.annotate(r["config"], (r["wall_s"], 100 * abs(r["error"])), fontsize=7)
    if scatter is not None:
        ax.axhline(100 * scatter, color="k", ls="--", lw=1, label="reference's seed scatter")
    if floor is not None:
        ax.axhline(100 * floor, color="r", ls=":", lw=1, label="noise floor (roundoff twins)")
    if scatter is not None or floor is not None:
        ax.legend()
    ax.set_xlabel("wall time of one run [s]")
    ax.set_ylabel(f"|error| of the mean force over {lo:g}-{hi:g} D [%]")
    ax.set_title("the pile: speed against error")
    fig.tight_layout()
    fig.savefig(os.path.join(args.store, "study.png"), dpi=120)
    # the curves, each configuration as deep as all its seeds went; beside them its tip and
    # shaft forces (mean over the seeds)
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4.5))
    for k, (name, rs) in enumerate(results.items()):
        grid = np.linspace(0.0, min(float(r["z"].max()) for r in rs), 200)
        for part, style in ((1, "-"), (2, ":")):
            bx.plot(
                grid,
                np.mean([np.interp(grid, r["parts"][0], r["parts"][part]) for r in rs], axis=0),
                style,
                color=f"C{k}",
                label=f"{name}: {'tip' if part == 1 else 'shaft'}",
            )
        curves = np.array([np.interp(grid, r["z"], r["F"]) for r in rs])
        if name in PAIRED:  # its second run dashed beside it
            second = np.array([np.interp(grid, r["second"][1], r["second"][2]) for r in rs])
            ax.plot(
                grid,
                second.mean(axis=0),
                "--",
                color=f"C{k}",
                label=f"{name}: {PAIRED[name][1][1]}",
            )
        m = curves.mean(axis=0)
        seeds_of = f"{len(rs)} seed{'s' if len(rs) > 1 else ''}"
        ax.plot(grid, m, color=f"C{k}", label=f"{name} ({seeds_of})")
        if len(rs) > 1:
            s = curves.std(axis=0, ddof=1)
            ax.fill_between(grid, m - s, m + s, color=f"C{k}", alpha=0.2)
    ax.set_xlabel("shoulder depth [D]")
    ax.set_ylabel("total pile force [N] (band: +- 1 SD over the seeds)")
    ax.legend(fontsize=7)
    bx.set_xlabel("shoulder depth [D]")
    bx.set_ylabel("tip and shaft force [N] (mean over the seeds)")
    bx.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(os.path.join(args.store, "curves.png"), dpi=120)
    write_summary(
        case.path("summary.json"),
        {
            "configs": rows,
            "window_D": [lo, hi],
            "reference_scatter": scatter,
            "noise_floor": floor,
            "seeds": seeds,
            "smoke": args.smoke,
            "store": args.store,
            "runs_made": sum(r["ran"] for rs in results.values() for r in rs),
            "wall_s": time.perf_counter() - t0,
        },
    )
    for r in rows:
        if r["error"] is not None and r["config"] != "reference":
            case.print(
                f"{r['config']}: error {100 * r['error']:+.2f} % against {r['against']}"
                + (f", speed-up {r['speed_up']:.2f}" if r["speed_up"] is not None else "")
            )
    if floor is not None:
        case.print(f"noise floor (roundoff twins): {100 * floor:.2f} % on the mean force")
    case.print(
        f"pile study: {len(rows)} configurations x {len(seeds)} seed(s) over {lo:g}-{hi:g} D; "
        "reference "
        f"{ref['mean_force_N']:.4g} N"
        if ref
        else f"pile study: {len(rows)} configurations, no reference run"
    )
