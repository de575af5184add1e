"""Every case under cases/ runs at a tiny size and leaves its results (so no case rots)."""

import json
import os
import shutil
import subprocess
import sys

import pytest

from femdem.io.cache import cache_folder

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
# every case's smallest run is its own --smoke (extra arguments where the test needs them)
TINY = {
    "demo_box.py": ["--smoke"],
    "bench_dem.py": ["--smoke"],
    "bench_pile.py": ["--smoke", "--quiet"],
    "chung_ooi.py": ["--smoke"],
    "bench_continuum.py": ["--smoke"],
    "coupled_block.py": ["--smoke"],
    "wave_reflection.py": ["--smoke"],
    "isotropic.py": ["--smoke"],
    "pile.py": ["--smoke", "--quiet"],
    "triaxial.py": ["--smoke"],
    "variants.py": ["--smoke"],
    "validation.py": ["--smoke", "--only", "chung_ooi,coupled_block_fem_layer"],
    "pile_study.py": ["--smoke"],
    "graded_cube.py": ["--smoke"],
}
# further variants of a case that take another code path
VARIANTS = [
    ("coupled_block.py", ["--smoke", "--continuum", "fem", "--handshake", "bridging"]),
    (
        "pile.py",
        ["--smoke", "--quiet", "--continuum", "fdm", "--outer", "stress", "--surcharge", "1e5"],
    ),
    ("pile.py", ["--smoke", "--quiet", "--grade", "2:4", "--no-cavity"]),
    ("bench_dem.py", ["--bonded", "--smoke"]),
    ("bench_dem.py", ["--floor", "--smoke"]),
    (
        "triaxial.py",
        [
            "--smoke",
            "--confinements",
            "2.5",
            "--rate-study",
            "--min-rate",
            "400",
            "--strain",
            "0.01",
        ],
    ),
]
RUNS = [(script, args) for script, args in sorted(TINY.items())] + VARIANTS


def test_every_case_has_a_tiny_run():
    cases = sorted(f for f in os.listdir(os.path.join(ROOT, "cases")) if f.endswith(".py"))
    assert cases and set(cases) == set(TINY), "add the new case to TINY with tiny arguments"


@pytest.fixture(scope="module")
def samples(tmp_path_factory):
    """One sample cache for the module's element tests."""
    return tmp_path_factory.mktemp("samples")


@pytest.mark.parametrize("script,args", RUNS, ids=[" ".join([s, *a[-4:]]) for s, a in RUNS])
def test_case_runs_tiny(script, args, tmp_path, samples):
    """The case copied out of the checkout and run there (a user's copy must not need the
    repository around it)."""
    here = tmp_path / "copy"
    here.mkdir()
    # variants.py runs the two element cases beside it, validation.py the verifications it names
    beside = {
        "variants.py": ["triaxial.py", "isotropic.py"],
        "validation.py": ["chung_ooi.py", "coupled_block.py"],
        "pile_study.py": ["pile.py"],
    }
    for name in [script] + beside.get(script, []):
        shutil.copy(os.path.join(ROOT, "cases", name), here / name)
    out = tmp_path / script[:-3]
    cmd = [sys.executable, str(here / script), "--out", str(out), *args]
    if script in ("isotropic.py", "triaxial.py", "variants.py", "graded_cube.py") or (
        "--bonded" in args
    ):
        cmd += ["--samples", str(samples)]
    if script in ("pile.py", "bench_pile.py"):
        # the suite's sample cache (FEMDEM_CACHE): the smoke rock is shared with the pile's
        # restart tests and the MPI test, built once per run of the suite
        cmd += ["--samples", cache_folder("samples")]
    res = subprocess.run(cmd, cwd=here, capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary
    if script == "demo_box.py":
        assert (out / "demo_box.png").stat().st_size > 1000
        assert (out / "particles.pvd").exists() and (out / "history.csv").exists()
        assert abs(summary["energy_balance_relative_error"]) < 0.05
    if script == "bench_dem.py" and "--bonded" in args:
        assert res.stdout.strip().splitlines()[-1].startswith("bonded pairs/s:")
        assert summary["bonded"]["active_pairs"] > 0 and summary["intact_bonds"] > 0
        # both laws ran on the same grains and (to a few pairs at the reach's edge) the same list
        assert (
            abs(summary["bonded"]["listed_pairs"] - summary["linear"]["listed_pairs"])
            <= 0.01 * summary["linear"]["listed_pairs"]
        )
    elif script == "bench_dem.py" and "--floor" in args:
        assert res.stdout.strip().splitlines()[-1].startswith("floor ns/particle-step: law ")
        ns = summary["ns_per_particle_step"]
        assert set(ns) == {"law", "normal only"}
        # the phases are parts of the step, each timed
        assert all(0 < row["pairs"] + row["integrate"] < row["step"] for row in ns.values())
    elif script == "bench_dem.py":
        assert res.stdout.strip().splitlines()[-1].startswith("particle-steps/s:")
    if script == "bench_pile.py":
        assert res.stdout.strip().splitlines()[-1].startswith("pile particle-steps/s: fem ")
        runs = {r["run"]: r for r in summary["runs"]}
        assert set(runs) == {"fem", "fdm", "bridging", "dem-alone"}
        for r in runs.values():  # the timed phases lie within the jacking's wall time
            timed = sum(
                v
                for k, v in r.items()
                if k.endswith("_us") and k not in ("us_per_grain_step", "other_us")
            )
            assert r["steps"] > 0 and 0 < timed <= 1.01 * r["us_per_grain_step"]
        assert runs["dem-alone"]["continuum_us"] == 0 < runs["fem"]["continuum_us"]
        assert (
            summary["paper_scene"]["hours"] > 0 and (out / "bench_pile.png").stat().st_size > 1000
        )
    if script == "coupled_block.py":
        assert (
            abs(summary["settlement_rel_error"]) < 0.05
            and (out / "coupled_block.png").stat().st_size > 1000
        )
        assert summary["outside_max_rel_diff"] < 0.05
    if script == "wave_reflection.py":
        assert res.stdout.strip().splitlines()[-1].startswith("R(10h) bridging/fem:")
        assert {(r["handshake"], r["direction"]) for r in summary["rows"]} == {
            (h, d) for h in ("bridging", "layer") for d in ("c2d", "d2c")
        }
    if script == "bench_continuum.py":
        assert res.stdout.strip().splitlines()[-1].startswith("zone-steps/s:")
        assert {r["backend"] for r in summary["rows"]} == {"fem", "fdm"}
        assert summary["timers_s"]["continuum"] > 0 and summary["timers_s"]["exchange"] > 0
        assert (out / "bench_continuum.csv").read_text().count("\n") == len(summary["rows"]) + 1
    if script == "isotropic.py":
        assert (out / "isotropic.png").stat().st_size > 1000
        assert summary["far"]["broken"] > 0 and summary["timing"]["ratio"] > 0
        for tag in ("far", "nofar"):
            assert abs(summary[tag]["ledger_relative_error"]) < 1e-3
    if script == "triaxial.py" and "--rate-study" in args:
        runs = summary["rate_study"]["runs"]["2.5"]
        assert [r["rate"] for r in runs] == [800.0, 400.0] and runs[1]["inertial_number"] < runs[0][
            "inertial_number"
        ]
        assert (
            summary["rows"][0]["rate"] == 400.0 and (out / "rate_study.png").stat().st_size > 1000
        )
        assert summary["rate_study"]["converged"]["2.5"] == (
            abs(runs[1]["q_peak"] - runs[0]["q_peak"]) < 0.03 * runs[1]["q_peak"]
            and abs(runs[1]["softening_index"] - runs[0]["softening_index"]) < 0.03
        )
    elif script == "triaxial.py":
        assert (out / "triaxial.png").stat().st_size > 1000
        rows = summary["rows"]
        assert [r["confinement"] for r in rows] == [0.5e6, 2.5e6] and summary["shape"] == "cylinder"
        assert all(r["q_peak"] > 0 and abs(r["ledger_relative_error"]) < 1e-4 for r in rows)
        # all within g_b > g_a bond
        assert all(
            r["coordination_installed"]["bonds"] > 4
            and r["coordination_installed"]["floating"] == 0
            and r["coordination_installed"]["far_field"] == 0
            for r in rows
        )
        assert all(r["coordination_consolidated"]["bonds"] > 4 for r in rows)
        assert res.stdout.strip().splitlines()[-1].startswith("softening-hardening transition")
    if script == "pile.py":
        run = summary
        assert res.stdout.strip().splitlines()[-1].startswith(f"pile: F(1D) {run['backend']}: ")
        assert run["F_1D_N"] > 0 and run["bonds_broken"] > 0
        assert abs(run["energy"]["relative"]) < 1e-3
        for name in ("history.csv", "slice.png", "particles.pvd"):
            assert (out / run["backend"] / name).exists()
        if "--surcharge" in args:
            assert run["scene"]["surcharge"] == 1e5 and run["scene"]["outer"] == "stress"
            # the dead load works
            assert run["energy"]["boundary_work_J"] != run["energy"]["pile_work_J"]
        if "--grade" in args:
            assert run["scene"]["grade"]["S_min"] == 2.0 and run["scene"]["grade"]["S_max"] == 4.0
            assert run["scene"]["scale"] == 2.0 and run["scene"]["grade_ratio"] == 2.0
            # fine grains in the core, coarse ones beyond, the transition between
            by = run["grains_by_scale"]
            assert by["fine"] > 0 and by["coarse"] > 0 and sum(by.values()) == run["grains"]
        else:
            assert run["scene"]["grade"] == {}
    if script == "chung_ooi.py":
        assert (out / "chung_ooi.png").exists()
    if script == "graded_cube.py":
        assert res.stdout.strip().splitlines()[-1].startswith("broken bonds in the transition")
        assert set(summary["stats"]) == {"fine", "coarse", "graded"}
        grains = {k: v["grains"] for k, v in summary["stats"].items()}
        assert grains["coarse"] < grains["graded"] < grains["fine"]
        assert all(summary["verdict"][f]["within"] in (True, False) for f in ("E_Pa", "nu"))
        assert (out / "graded_cube.png").stat().st_size > 1000 and (out / "history.csv").exists()
    if script == "variants.py":
        rows = {r["variant"]: r for r in summary["rows"]}
        assert set(rows) == {"baseline", "authors"} and rows["authors"]["update"] == "authors"
        assert rows["baseline"]["q_peak_MPa"] != rows["authors"]["q_peak_MPa"]
        assert (out / "comparison.md").read_text().count("\n") == 4 and (
            out / "comparison.png"
        ).exists()
        assert res.stdout.strip().splitlines()[-1].startswith("variants reproducing both claims:")
    elif script == "validation.py":
        assert res.stdout.strip().splitlines()[-1].startswith("validation: ")
        assert (
            summary["runs"] == ["chung_ooi", "coupled_block_fem_layer"]
            and summary["total"] == len(summary["checks"]) > 8
            and summary["passed"] <= summary["total"]
        )
        assert {r["run"] for r in summary["checks"]} == set(summary["runs"])
        assert (out / "validation.md").read_text().count("| chung_ooi | test ") == 8
        assert (out / "validation.png").stat().st_size > 1000
    elif script == "pile_study.py":
        # (the copy's own store: nothing goes into the checkout)
        store = here.parent / "docs" / "results" / "pile"
        assert (
            res.stdout.strip()
            .splitlines()[-1]
            .startswith("pile study: 4 configurations x 1 seed(s)")
        )
        assert [r["config"] for r in summary["configs"]] == [
            "reference",
            "twin",
            "fdm",
            "all-dem",
        ] and summary["runs_made"] == 4
        ref, twin, fdm, pair = summary["configs"]
        # the roundoff twin: against the reference on its seed, and that is the noise floor
        assert twin["against"] == "reference" and twin["speed_up"] is None
        assert twin["error"] == pytest.approx(twin["mean_force_N"] / ref["mean_force_N"] - 1.0)
        assert twin["noise_floor"][0]["mean_difference"] == pytest.approx(twin["error"])
        assert summary["noise_floor"] == pytest.approx(abs(twin["error"]))
        assert "The noise floor, from roundoff twins" in (store / "study.md").read_text()
        assert json.loads((store / "twin_seed0" / "summary.json").read_text())["nudge_ulps"] == 1
        assert fdm["error"] is not None and abs(fdm["error"]) < 0.5 and fdm["wall_s"] > 0
        assert fdm["against"] == "reference"
        # the pair: its coupled run against its own all-DEM run, from the stored histories
        assert pair["against"] == "all-DEM" and pair["wall_s"] > 0
        runs = json.loads((store / "all-dem_seed0" / "summary.json").read_text())["runs"]
        assert pair["error"] == pytest.approx(
            pair["mean_force_N"] / pair["against_mean_force_N"] - 1.0
        ) and pair["speed_up"] == pytest.approx(runs["all-DEM"]["wall_s"] / runs["fem"]["wall_s"])
        assert (store / "all-dem_seed0" / "history_all_dem.csv").exists()
        assert (store / "study.md").read_text().count("| fdm |") == 1 and (
            store / "study.png"
        ).stat().st_size > 1000
        assert (store / "fdm_seed0" / "history.csv").exists()
        # the stored runs are kept
        again = subprocess.run(cmd, cwd=here, capture_output=True, text=True, timeout=300)
        assert (
            again.returncode == 0
            and json.loads((out / "summary.json").read_text())["runs_made"] == 0
        )
        # a run carried to a new machine: its checkpoint stashed in the store, the study's
        # --out gone, the run resumed from the stash (here the finished run's last checkpoint,
        # so no step is redone) gives the same curve, and the stash goes once it is stored
        first = json.loads((store / "reference_seed0" / "summary.json").read_text())
        (store / "reference_seed0" / "summary.json").unlink()
        # --report tables what is stored and runs nothing: the reference is left out
        report = subprocess.run(
            cmd + ["--report"], cwd=here, capture_output=True, text=True, timeout=120
        )
        assert report.returncode == 0, report.stdout[-2000:] + report.stderr[-2000:]
        told = json.loads((out / "summary.json").read_text())
        assert [r["config"] for r in told["configs"]] == ["twin", "fdm", "all-dem"]
        assert told["runs_made"] == 0 and told["configs"][1]["error"] is None
        # (a twin whose partner is not stored: no error and no noise floor, not a wrong one)
        assert told["configs"][0]["error"] is None and told["noise_floor"] is None
        assert told["configs"][0]["against"] == "reference (not stored)"
        table = (store / "study.md").read_text()
        # (its history is still under --out: listed with how deep it went)
        assert "No run stored yet: reference." in table and "reference seed 0 at " in table
        stashed = subprocess.run(
            cmd + ["--only", "reference", "--stash"],
            cwd=here,
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert stashed.returncode == 0, stashed.stdout[-2000:] + stashed.stderr[-2000:]
        assert stashed.stdout.strip().splitlines()[-1].startswith("pile study: stashed 1 ")
        unfinished = store / "reference_seed0" / "unfinished" / "fem"
        assert (unfinished / "state.pkl.xz").stat().st_size > 1000
        assert (unfinished / "start.pkl.xz").stat().st_size > 1000
        assert (unfinished / "history.csv").exists()
        # stashed again, the run's unchanging start is not written again (git keeps it once)
        made = (unfinished / "start.pkl.xz").stat().st_mtime_ns
        again = subprocess.run(
            cmd + ["--only", "reference", "--stash"], cwd=here, capture_output=True, timeout=120
        )
        assert again.returncode == 0 and (unfinished / "start.pkl.xz").stat().st_mtime_ns == made
        shutil.rmtree(out / "reference_seed0")
        moved = subprocess.run(
            cmd + ["--only", "reference"], cwd=here, capture_output=True, text=True, timeout=300
        )
        assert moved.returncode == 0, moved.stdout[-2000:] + moved.stderr[-2000:]
        assert "going on from the stashed checkpoint" in moved.stdout
        second = json.loads((store / "reference_seed0" / "summary.json").read_text())
        assert second["steps"] == first["steps"] and second["F_1D_N"] == first["F_1D_N"]
        assert not unfinished.parent.exists()
    if script in ("chung_ooi.py", "wave_reflection.py"):  # the one phase timer, printed and stored
        assert summary["timers_s"]["pairs"] > 0 and "integrate" in res.stdout


def test_demo_box_spreads_its_dem_over_two_ranks(tmp_path):
    """``mpirun -n 2 demo_box.py --smoke``: the DEM over two ranks settles the 64 grains to the
    one-rank run's bed (height and porosity within 1 %; the platen's stick-slip on 64 grains
    is chaotic, so its stresses are not compared), closes its ledger, and writes every grain
    in every snapshot."""
    import re

    mpirun = os.path.join(os.path.dirname(sys.executable), "mpirun")
    shutil.copy(os.path.join(ROOT, "cases", "demo_box.py"), tmp_path / "demo_box.py")
    summaries = {}
    for ranks in (1, 2):
        out = tmp_path / f"ranks{ranks}"
        res = subprocess.run(
            [
                mpirun,
                "-n",
                str(ranks),
                sys.executable,
                str(tmp_path / "demo_box.py"),
                "--smoke",
                "--out",
                str(out),
            ],
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=900,
        )
        assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
        summaries[ranks] = json.loads((out / "summary.json").read_text())
    one, two = summaries[1], summaries[2]
    assert two["ranks"] == 2 and two["grains"] == one["grains"] == 64
    for key in ("settled_height_m", "settled_porosity"):
        assert abs(two[key] - one[key]) < 0.01 * one[key], key
    assert abs(two["energy_balance_relative_error"]) < 0.05
    snapshots = sorted((tmp_path / "ranks2").glob("particles_*.vtu"))
    assert len(snapshots) > 3
    assert all(re.search(r'NumberOfPoints="64"', f.read_text()) for f in snapshots)


def test_isotropic_spreads_its_dem_over_two_ranks(tmp_path):
    """``mpirun -n 2 isotropic.py --spread-dem``: both runs (with and without far field), each
    with its DEM over the two ranks, give the one-rank runs' peaks and breaks (a 426-grain cube,
    0.8 mm: slabs of 0.4 mm stay thicker than the ghost width)."""
    mpirun = os.path.join(os.path.dirname(sys.executable), "mpirun")
    shutil.copy(os.path.join(ROOT, "cases", "isotropic.py"), tmp_path / "isotropic.py")
    common = [
        "--smoke",
        "--size",
        "0.8",
        "--timing-steps",
        "0",
        "--samples",
        str(tmp_path / "samples"),
    ]
    summaries = {}
    for ranks, extra in ((1, []), (2, ["--spread-dem"])):
        out = tmp_path / f"ranks{ranks}"
        res = subprocess.run(
            [
                mpirun,
                "-n",
                str(ranks),
                sys.executable,
                str(tmp_path / "isotropic.py"),
                *common,
                *extra,
                "--out",
                str(out),
            ],
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=900,
        )
        assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
        summaries[ranks] = json.loads((out / "summary.json").read_text())
    one, two = summaries[1], summaries[2]
    assert two["dem_ranks"] == 2 and one["dem_ranks"] == 1
    for tag in ("far", "nofar"):
        assert abs(two[tag]["p_peak"] - one[tag]["p_peak"]) < 0.01 * one[tag]["p_peak"], tag
        assert (
            one[tag]["broken"] > 50
            and abs(two[tag]["broken"] - one[tag]["broken"]) <= 0.05 * one[tag]["broken"]
        )
    assert (tmp_path / "ranks2" / "isotropic.png").stat().st_size > 1000


def test_coupled_block_spreads_its_dem_over_two_ranks(tmp_path):
    """``mpirun -n 2 coupled_block.py --spread-dem``: the DEM core over both ranks, each handing
    the continuum its own shell grains, settles as with the DEM on rank 0 (the bridging
    relaxation within 1e-9, the layer's cycles stop at their tolerance: within 1e-6)."""
    mpirun = os.path.join(os.path.dirname(sys.executable), "mpirun")
    shutil.copy(os.path.join(ROOT, "cases", "coupled_block.py"), tmp_path / "coupled_block.py")
    for handshake, tol in (("layer", 1e-6), ("bridging", 1e-9)):
        summaries = []
        for extra in ([], ["--spread-dem"]):
            out = tmp_path / f"{handshake}{len(extra)}"
            res = subprocess.run(
                [
                    mpirun,
                    "-n",
                    "2",
                    sys.executable,
                    str(tmp_path / "coupled_block.py"),
                    "--smoke",
                    "--continuum",
                    "fem",
                    "--handshake",
                    handshake,
                    *extra,
                    "--out",
                    str(out),
                ],
                cwd=ROOT,
                capture_output=True,
                text=True,
                timeout=900,
            )
            assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
            summaries.append(json.loads((out / "summary.json").read_text()))
        one, two = summaries
        assert (
            two["dem_spread"]
            and not one["dem_spread"]
            and two["shell_grains"] == one["shell_grains"]
        )
        assert abs(two["settlement_dem_m"] / one["settlement_dem_m"] - 1) < tol, handshake
        assert two["steps_or_cycles"] == one["steps_or_cycles"]


def _smoke_on_two_ranks_with_and_without_spread(tmp_path, script):
    """The summaries of ``mpirun -n 2 <script> --smoke`` with the DEM on rank 0 and with
    ``--spread-dem``."""
    mpirun = os.path.join(os.path.dirname(sys.executable), "mpirun")
    shutil.copy(os.path.join(ROOT, "cases", script), tmp_path / script)
    summaries = []
    for extra in ([], ["--spread-dem"]):
        out = tmp_path / f"run{len(extra)}"
        res = subprocess.run(
            [
                mpirun,
                "-n",
                "2",
                sys.executable,
                str(tmp_path / script),
                "--smoke",
                *extra,
                "--out",
                str(out),
            ],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=900,
        )
        assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
        summaries.append(json.loads((out / "summary.json").read_text()))
    return summaries


def test_wave_reflection_spreads_its_chain_over_two_ranks(tmp_path):
    """``mpirun -n 2 wave_reflection.py --smoke --spread-dem``: the chain in slabs over both
    ranks reflects what the chain on rank 0 does (a linear chain: to roundoff)."""
    one, two = _smoke_on_two_ranks_with_and_without_spread(tmp_path, "wave_reflection.py")
    assert two["dem_spread"] and not one["dem_spread"] and two["ranks"] == 2
    assert len(two["rows"]) == len(one["rows"]) == 4
    for a, b in zip(one["rows"], two["rows"]):
        assert (a["handshake"], a["direction"]) == (b["handshake"], b["direction"])
        assert abs(b["R"] - a["R"]) <= 1e-10 * a["R"], (a, b)


def test_chung_ooi_spreads_its_scenes_over_two_ranks(tmp_path):
    """``mpirun -n 2 chung_ooi.py --smoke --spread-dem``: every scene on both ranks gives the
    table of the scenes on rank 0, to the last bit (one or two grains: sums of one term)."""
    one, two = _smoke_on_two_ranks_with_and_without_spread(tmp_path, "chung_ooi.py")
    assert two["dem_spread"] and not one["dem_spread"] and len(one["rows"]) > 10
    assert two["rows"] == one["rows"] and two["timers_over_ranks_s"]


def test_pile_jacks_with_its_dem_spread_over_two_ranks(tmp_path):
    """``mpirun -n 2 pile.py --smoke --spread-dem``: the rock consolidated on rank 0 is spread
    over both ranks for the jacking; the case gathers the grains for its frames and slice and
    writes what the one-rank case writes (the curve against the DEM on rank 0:
    tests/mpi/test_pile_mpi.py)."""
    mpirun = os.path.join(os.path.dirname(sys.executable), "mpirun")
    out = tmp_path / "out"
    pile = [os.path.join(ROOT, "cases", "pile.py"), "--smoke", "--quiet", "--out", str(out)]
    two = (
        [mpirun, "-n", "2", sys.executable] + pile + ["--spread-dem", "--checkpoint-every", "2000"]
    )
    res = subprocess.run(two, cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    run = json.loads((out / "fem" / "summary.json").read_text())
    assert run["dem_spread"] and run["ranks"] == 2 and run["F_1D_N"] > 0 and run["bonds_broken"] > 0
    assert abs(run["energy"]["relative"]) < 1e-3
    for name in ("history.csv", "slice.png", "particles.pvd", "checkpoint.pkl"):
        assert (out / "fem" / name).exists()
    # the last set's parts only
    assert len(list((out / "fem").glob("checkpoint.pkl.*.rank*of2"))) == 2
    # resumed from its parts, the finished run is not redone and reports the same
    res = subprocess.run(two + ["--resume"], cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    again = json.loads((out / "fem" / "summary.json").read_text())
    assert again["F_1D_N"] == run["F_1D_N"] and again["bonds_broken"] == run["bonds_broken"]
    # on one rank without --spread-dem the set is refused by name, before any work (the checkpoint
    # names the option that differs; the pile's own check names the ranks when the options agree)
    res = subprocess.run(
        [sys.executable] + pile + ["--resume"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert res.returncode != 0 and "--spread-dem True there, False here" in res.stderr, res.stderr
