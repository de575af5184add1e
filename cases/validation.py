"""The verifications a user can rerun, and the page that reports them (docs/validation.md).

Runs the cases that check femdem against an analytical answer, a conservation law or an
independent computation, each as a subprocess at its default size (--smoke: each at its
smoke size), reads each case's summary.json and judges each figure against its criterion:
- chung_ooi: the eight impact tests of Chung & Ooi (2011) against their formulas, over the
  whole sweep of each (the unit tests, tests/dem/test_chung_ooi.py, take one point each):
  tests 1-3 within 1 % and 4, 6 and 8 within 2 % (relative); test 5 by the absolute error,
  psi2 within 0.1 deg, since psi2 = psi1 - 7 deg crosses zero at the sliding regime's edge,
  where a relative error says nothing (5 % of a 1 deg psi2); test 7's two spinning spheres
  symmetric to the last bit;
- bench_continuum: the thick-walled cylinder (Lamé) with each back-end and mode, the largest
  relative error of u_r on the finest mesh within 1 % and below the coarsest mesh's;
- wave_reflection: a pulse of ten mesh sizes crossing the overlap both ways, its reflection
  coefficient with each handshake and back-end under 5 %;
- coupled_block: a DEM core in an elastic box, with each back-end and handshake, against the
  box all in continuum: the settlement within 5 %, the far field within 5 %;
- isotropic: the bonded rock under isotropic load (the paper's Fig. 1 claim): the stress lost
  after the peak under 5 % with far field and at least 10 % without, both ledgers closed
  within 1e-3 of the work;
- pile: the default pile jacked 1 D, its coupled energy books closed within 1e-5 of the pile's
  work (its force is reported, not judged: the pile study compares forces against their
  noise floor, docs/pile.md).
The triaxial calibration (Fig. 3) takes hours and is not rerun here: docs/element_tests.md
has its figures and its command.

Writes under --out each case's own folder, validation.csv (one row a check), validation.png
(each figure over its criterion), validation.md and summary.json; --docs also writes
docs/validation.md and the cases' summaries under docs/results/validation/.
Run:  .venv/bin/python cases/validation.py [--only chung_ooi,pile] [--docs]
"""

import csv
import json
import os
import shutil
import subprocess
import sys
import time

from mpi4py import MPI

from femdem.errors import InputError
from femdem.io.case import Case
from femdem.io.history import write_summary

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
MPIRUN = os.path.join(os.path.dirname(sys.executable), "mpirun")

# each verification: its command (script, arguments, ranks) and what to read from its summary
RUNS = {
    "chung_ooi": ("chung_ooi.py", [], 1),
    "bench_continuum": ("bench_continuum.py", [], 1),
    "wave_reflection": ("wave_reflection.py", [], 1),
    "coupled_block_fem_layer": (
        "coupled_block.py",
        ["--continuum", "fem", "--handshake", "layer"],
        1,
    ),
    "coupled_block_fem_bridging": (
        "coupled_block.py",
        ["--continuum", "fem", "--handshake", "bridging"],
        1,
    ),
    "coupled_block_fdm_layer": (
        "coupled_block.py",
        ["--continuum", "fdm", "--handshake", "layer"],
        1,
    ),
    "coupled_block_fdm_bridging": (
        "coupled_block.py",
        ["--continuum", "fdm", "--handshake", "bridging"],
        1,
    ),
    "isotropic": ("isotropic.py", [], 2),
    "pile": ("pile.py", [], 1),
}

case = Case("validation", __doc__.splitlines()[0], comm=MPI.COMM_WORLD)
case.parser.add_argument(
    "--only", default=None, help=f"comma-separated runs to do (default all: {','.join(RUNS)})"
)
case.parser.add_argument(
    "--docs",
    action="store_true",
    help="also write docs/validation.md and the summaries under docs/results/validation/",
)
case.parser.add_argument(
    "--smoke", action="store_true", help="each case at its smoke size (the page says so)"
)
case.parser.add_argument(
    "--reuse",
    action="store_true",
    help="judge the summaries an earlier run left under --out instead of running the cases again",
)
args = case.parse()
names = list(RUNS) if args.only is None else [n.strip() for n in args.only.split(",") if n.strip()]
unknown = [n for n in names if n not in RUNS]
if unknown or not names:
    case.parser.error(
        f"--only: unknown runs {unknown}; choose from {','.join(RUNS)}"
        if unknown
        else "--only: name at least one run"
    )


def check(rows, name, what, measured, criterion, ok, reference=None, limit=None, above=False):
    """One judged figure; ``limit``: the number its criterion names (``above``: it must reach
    it, else stay under it), for the plot of each figure over its limit."""
    rows.append(
        {
            "run": name,
            "check": what,
            "measured": measured,
            "reference": reference,
            "criterion": criterion,
            "ok": bool(ok),
            "limit": limit,
            "above": above,
        }
    )


def judge_chung_ooi(s, name, rows):
    # the relative error, as the tests judge it, but for test 5: psi2 = psi1 - 7 deg crosses zero
    # at the sliding regime's edge, where a relative error says nothing (psi2 = 1 deg at
    # psi1 = 8 deg), so it is judged by the absolute one; test 7 must be symmetric to the bit
    relative = {1: 0.01, 2: 0.01, 3: 0.01, 4: 0.02, 6: 0.02, 8: 0.02}
    absolute = {5: (0.1, "deg")}
    in_scope = [r for r in s["rows"] if r["sliding"] in (None, True)]
    for t in sorted({r["test"] for r in in_scope}):
        mine = [r for r in in_scope if r["test"] == t]
        worst = max(mine, key=lambda r: r["relative_error"])
        where = f"{worst['case']}, {worst['quantity']}"
        if t in relative:
            check(
                rows,
                name,
                f"test {t}: worst relative error of {len(mine)} ({where})",
                worst["relative_error"],
                f"< {100 * relative[t]:g} %",
                worst["relative_error"] < relative[t],
                limit=relative[t],
            )
        elif t in absolute:
            lim, unit = absolute[t]
            err = max(abs(r["femdem"] - r["analytical"]) for r in mine)
            check(
                rows,
                name,
                f"test {t}: worst absolute error of {len(mine)} in the sliding regime "
                f"(worst relative {100 * worst['relative_error']:.2g} % at {where})",
                err,
                f"< {lim:g}{' ' + unit if unit else ''}",
                err < lim,
                limit=lim,
            )
        else:
            check(
                rows,
                name,
                f"test {t}: {where}",
                worst["femdem"],
                "exactly 0 (symmetry)",
                worst["femdem"] == 0.0,
            )


def judge_bench_continuum(s, name, rows):
    for be, mode in sorted({(r["backend"], r["mode"]) for r in s["rows"]}):
        sel = [r for r in s["rows"] if r["backend"] == be and r["mode"] == mode]
        fine = min(sel, key=lambda r: r["h"]) if "h" in sel[0] else sel[-1]
        coarse = max(sel, key=lambda r: r["h"]) if "h" in sel[0] else sel[0]
        check(
            rows,
            name,
            f"Lamé cylinder, {be} {mode}: max relative error of u_r, finest mesh",
            fine["error"],
            "< 1 % and below the coarsest mesh's",
            fine["error"] < 0.01 and fine["error"] < coarse["error"],
            reference=coarse["error"],
            limit=0.01,
        )


def judge_wave_reflection(s, name, rows):
    for key, R in sorted(s["R_10h_worst_direction"].items()):
        check(
            rows,
            name,
            f"reflection of a 10 h pulse, {key}, worse direction",
            R,
            "< 5 %",
            R is not None and R < 0.05,
            limit=0.05,
        )


def judge_coupled_block(s, name, rows):
    tag = f"{s['continuum']} {s['handshake']}"
    check(
        rows,
        name,
        f"{tag}: settlement against the all-continuum box",
        s["settlement_rel_error"],
        "below 5 % either way",
        abs(s["settlement_rel_error"]) < 0.05,
        reference=s["settlement_continuum_m"],
        limit=0.05,
    )
    check(
        rows,
        name,
        f"{tag}: far field against the all-continuum box (max relative)",
        s["outside_max_rel_diff"],
        "< 5 %",
        s["outside_max_rel_diff"] < 0.05,
        limit=0.05,
    )


def judge_isotropic(s, name, rows):
    far, nofar = s["far"]["stress_loss_after_peak"], s["nofar"]["stress_loss_after_peak"]
    check(
        rows,
        name,
        "Fig. 1: stress lost after the peak, with far field",
        far,
        "< 5 % (ductile)",
        far < 0.05,
        limit=0.05,
    )
    check(
        rows,
        name,
        "Fig. 1: stress lost after the peak, without far field",
        nofar,
        ">= 10 % (collapse)",
        nofar >= 0.10,
        limit=0.10,
        above=True,
    )
    for tag in ("far", "nofar"):
        e = s[tag]["ledger_relative_error"]
        check(
            rows,
            name,
            f"energy ledger ({tag})",
            e,
            "below 1e-3 of the work either way",
            abs(e) < 1e-3,
            limit=1e-3,
        )


def judge_pile(s, name, rows):
    e = s["energy"]["relative"]
    check(
        rows,
        name,
        "coupled energy books, created over the pile's work",
        e,
        "below 1e-5 either way",
        abs(e) < 1e-5,
        limit=1e-5,
    )
    check(rows, name, "pile force at 1 D (reported, not judged)", s["F_1D_N"], "-", True)


JUDGES = {
    "chung_ooi": judge_chung_ooi,
    "bench_continuum": judge_bench_continuum,
    "wave_reflection": judge_wave_reflection,
    "isotropic": judge_isotropic,
    "pile": judge_pile,
}


def judge(name, summary, rows):
    fn = JUDGES.get(name) or (judge_coupled_block if name.startswith("coupled_block") else None)
    fn(summary, name, rows)


def run(name, earlier):
    """Run one verification case into its folder (``--reuse``: read what an earlier run left
    there, its wall time from ``earlier``); returns (summary, wall s, command)."""
    script, extra, ranks = RUNS[name]
    out = case.path(name)
    command = (f"mpirun -n {ranks} " if ranks > 1 else "") + " ".join([f"cases/{script}", *extra])
    if args.reuse:
        path = os.path.join(out, "summary.json")
        if not os.path.exists(path):
            raise InputError(f"validation: --reuse: no {path}; run without --reuse first.")
        with open(path) as fh:
            return json.load(fh), earlier.get(command, float("nan")), command
    cmd = [sys.executable, os.path.join(HERE, script), "--out", out, "--quiet", *extra] + (
        ["--smoke"] if args.smoke else []
    )
    if ranks > 1:
        cmd = [MPIRUN, "-n", str(ranks), *cmd]
    t0 = time.perf_counter()
    res = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if res.returncode != 0:
        raise InputError(
            f"validation: {name} failed (exit "
            f"{res.returncode}):\n{res.stdout[-2000:]}{res.stderr[-2000:]}"
        )
    with open(os.path.join(out, "summary.json")) as fh:
        return json.load(fh), wall, command


def fmt(v):
    if isinstance(v, bool) or v is None:
        return "" if v is None else str(v)
    return f"{v:.3g}" if isinstance(v, float) else str(v)


def judged(rows):
    return sum(r["criterion"] != "-" for r in rows)


def passed(rows):
    return sum(r["ok"] for r in rows if r["criterion"] != "-")


def page(rows, commands):
    when = time.strftime("%Y-%m-%d %H:%M", time.gmtime())
    size = (
        "each case at its smoke size (`--smoke`)" if args.smoke else "each case at its default size"
    )
    lines = [
        "# Validation",
        "",
        f"Generated by `.venv/bin/python cases/validation.py{' --smoke' if args.smoke else ''}` on "
        f"{when} UTC, {size}; do not edit by hand. The criteria and why: the docstring of "
        "`cases/validation.py`; "
        "the formulas: `docs/theory.md`. With `--docs` it writes this page as `docs/validation.md` "
        "and the cases' summaries under `docs/results/validation/`.",
        "",
        f"**{passed(rows)} of {judged(rows)} checks pass.**",
        "",
        "![each figure over its criterion's limit](results/validation/validation.png)",
        "",
        "| run | check | measured | reference | criterion | passes |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        verdict = "-" if r["criterion"] == "-" else "yes" if r["ok"] else "**no**"
        lines.append(
            f"| {r['run']} | {r['check']} | {fmt(r['measured'])} | {fmt(r['reference'])} | "
            f"{r['criterion']} | {verdict} |"
        )
    lines += ["", "Commands and wall times on this machine:", ""]
    lines += [f"- `{c}`: {w:.0f} s" for c, w in commands]
    lines += [
        "",
        "Not rerun here: the triaxial calibration (the paper's Fig. 3; 1 to 3 hours): "
        "`docs/element_tests.md` has its figures and its command.",
        "",
    ]
    return "\n".join(lines)


if case.rank == 0:
    rows, commands, summaries = [], [], {}
    earlier = {}
    if args.reuse and os.path.exists(case.path("summary.json")):
        with open(case.path("summary.json")) as fh:
            earlier = {c["command"]: c["wall_s"] for c in json.load(fh).get("commands", [])}
    for name in names:
        summary, wall, command = run(name, earlier)
        summaries[name] = summary
        judge(name, summary, rows)
        commands.append((command, wall))
        case.print(
            f"{name}: {wall:.0f} s, "
            + ", ".join(
                f"{fmt(r['measured'])} ({'ok' if r['ok'] else 'FAILS'})"
                for r in rows
                if r["run"] == name
            )
        )
    with open(case.path("validation.csv"), "w", newline="") as fh:  # (History holds numbers only)
        w = csv.DictWriter(
            fh, ["run", "check", "measured", "reference", "criterion", "limit", "above", "ok"]
        )
        w.writeheader()
        w.writerows(rows)
    text = page(rows, commands)
    with open(case.path("validation.md"), "w") as fh:
        fh.write(text)
    write_summary(
        case.path("summary.json"),
        {
            "smoke": args.smoke,
            "runs": names,
            "checks": rows,
            "passed": passed(rows),
            "total": judged(rows),
            "commands": [{"command": c, "wall_s": w} for c, w in commands],
        },
    )
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    # each figure over its limit (under 1 passes; a figure that must reach its limit, the limit
    # over it), on a log scale: how much room each check has
    plotted = [r for r in rows if r["limit"]]
    share = [
        max(
            r["limit"] / max(abs(r["measured"]), 1e-300)
            if r["above"]
            else abs(r["measured"]) / r["limit"],
            1e-8,
        )
        for r in plotted
    ]
    fig, ax = plt.subplots(figsize=(9, 0.28 * len(plotted) + 1.5))
    ax.barh(
        range(len(plotted)), share, color=["tab:green" if r["ok"] else "tab:red" for r in plotted]
    )
    ax.axvline(1.0, color="k", lw=1)
    ax.set_yticks(
        range(len(plotted)), [f"{r['run']}: {r['check']}"[:80] for r in plotted], fontsize=6
    )
    ax.set_xscale("log")
    ax.invert_yaxis()
    ax.set_xlabel("figure / its criterion's limit (under 1 passes)")
    ax.set_title(
        f"validation: {passed(rows)} of {judged(rows)} checks pass"
        + (" (smoke sizes)" if args.smoke else "")
    )
    fig.tight_layout()
    fig.savefig(case.path("validation.png"), dpi=120)
    if args.docs:
        with open(os.path.join(ROOT, "docs", "validation.md"), "w") as fh:
            fh.write(text)
        folder = os.path.join(ROOT, "docs", "results", "validation")
        os.makedirs(folder, exist_ok=True)
        for name in names:
            shutil.copyfile(
                os.path.join(case.path(name), "summary.json"), os.path.join(folder, f"{name}.json")
            )
        shutil.copyfile(case.path("validation.png"), os.path.join(folder, "validation.png"))
    case.print(
        f"validation: {passed(rows)} of {judged(rows)} checks pass"
        + (" (smoke sizes)" if args.smoke else "")
    )
