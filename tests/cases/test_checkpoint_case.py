"""A long case stopped by SIGTERM writes a last checkpoint and exits; run again with --resume
it finishes with the same history, bit for bit, as a run never stopped."""

import json
import os
import signal
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
ARGS = [
    "--size",
    "0.6",
    "--strain",
    "0.01",
    "--rate",
    "800",
    "--confinements",
    "0.5,2.5",
    "--no-rate-study",
    "--quiet",
]


def _triaxial(out, samples, *extra):
    return [
        sys.executable,
        os.path.join(ROOT, "cases", "triaxial.py"),
        "--out",
        str(out),
        "--samples",
        str(samples),
        *ARGS,
        *extra,
    ]


# one thread per run: the straight run goes on the
# other core while the stopped one is cut and resumed
ENV = {**os.environ, "NUMBA_NUM_THREADS": "1"}


def _start(cmd, cwd=None):
    return subprocess.Popen(
        cmd, cwd=cwd, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def _finished(proc, timeout=900):
    out, err = proc.communicate(timeout=timeout)
    assert proc.returncode == 0, err[-3000:]
    return out


def _stopped_after_a_checkpoint(cmd, ckpt, cwd=None):
    """Start ``cmd``, send SIGTERM once ``ckpt`` exists; returns the stopped run's stderr."""
    proc = _start(cmd, cwd)
    t0 = time.time()
    while not ckpt.exists() and proc.poll() is None and time.time() - t0 < 600:
        time.sleep(0.2)
    assert ckpt.exists() and proc.poll() is None, "no checkpoint before the run ended"
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode != 0 and "SIGTERM" in err and "--resume" in err, err[-2000:]
    return err


def test_sigterm_then_resume_equals_a_straight_run(tmp_path):
    straight = tmp_path / "straight"
    cut = tmp_path / "cut"
    # each run makes its own sample (the same one, from
    # the same seed) so the two never share a cache file
    run = _start(_triaxial(straight, tmp_path / "samples_a"))
    samples = tmp_path / "samples_b"
    _stopped_after_a_checkpoint(
        _triaxial(cut, samples, "--checkpoint-every", "1000"), cut / "checkpoint.pkl"
    )
    assert not (cut / "summary.json").exists()
    _finished(_start(_triaxial(cut, samples, "--checkpoint-every", "1000", "--resume")))
    _finished(run)
    for name in ("history_0.5MPa.csv", "history_2.5MPa.csv"):
        assert (cut / name).read_bytes() == (straight / name).read_bytes(), name
    a, b = (json.loads((d / "summary.json").read_text()) for d in (straight, cut))
    timing = ("wall_s", "timers_s")
    for ra, rb in zip(a["rows"], b["rows"]):
        assert {k: v for k, v in ra.items() if k not in timing} == {
            k: v for k, v in rb.items() if k not in timing
        }
    # resuming with other options is refused by name
    res = subprocess.run(
        _triaxial(cut, samples, "--resume", "--seed", "3"),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode != 0 and "--seed 0 there, 3 here" in res.stderr, res.stderr[-2000:]


def _pile(out, *extra):
    # the default sample cache (the suite's FEMDEM_CACHE):
    # the smoke's rock is shared with the other pile tests
    return [
        sys.executable,
        os.path.join(ROOT, "cases", "pile.py"),
        "--out",
        str(out),
        "--smoke",
        "--quiet",
        "--continuum",
        "fem",
        "--depth",
        "0.08",
        *extra,
    ]


def _rows(d):
    """A pile run's history rows without the wall-clock column."""
    lines = (d / "fem" / "history.csv").read_text().splitlines()
    head = lines[0].split(",")
    keep = [i for i, k in enumerate(head) if k != "wall_s"]
    return [[ln.split(",")[i] for i in keep] for ln in lines]


def test_pile_under_mpirun_runs_on_rank_zero_and_a_sigterm_resumes(tmp_path):
    """``mpirun -n 2 pile.py`` (--layout rank0, the default): rank 0 runs the whole pile with the
    cores as DEM threads while rank 1 sleeps, so the history is the one process's; SIGTERM to
    mpirun: rank 0 writes its checkpoint and the job stops (rank 1 does not die first), and the
    same command with --resume finishes with the same rows."""
    mpirun = os.path.join(os.path.dirname(sys.executable), "mpirun")
    alone = tmp_path / "alone"
    _finished(_start(_pile(alone), cwd=ROOT))
    cut = tmp_path / "cut"
    two = lambda out, *extra: [mpirun, "-n", "2"] + _pile(out, *extra)  # noqa: E731
    _stopped_after_a_checkpoint(
        two(cut, "--checkpoint-every", "3000"), cut / "fem" / "checkpoint.pkl", cwd=ROOT
    )
    out = _finished(_start(two(cut, "--checkpoint-every", "3000", "--resume"), cwd=ROOT))
    assert "resuming fem" in out and out.strip().splitlines()[-1].startswith("pile: F(1D) fem: ")
    assert len(_rows(alone)) > 50 and _rows(cut) == _rows(alone)
    summary = json.loads((cut / "fem" / "summary.json").read_text())
    assert summary["layout"] == "rank0" and summary["ranks"] == 1


def test_pile_sigterm_then_resume_equals_a_straight_run(tmp_path):
    """The coupled pile (DEM, FEM far field, layer handshake) stopped by SIGTERM part-way and
    resumed: the same history and F(1D) as a run never stopped."""
    straight = tmp_path / "straight"
    cut = tmp_path / "cut"
    run = _start(_pile(straight), cwd=ROOT)
    _stopped_after_a_checkpoint(
        _pile(cut, "--checkpoint-every", "3000"), cut / "fem" / "checkpoint.pkl", cwd=ROOT
    )
    assert not (cut / "fem" / "summary.json").exists()
    out = _finished(_start(_pile(cut, "--checkpoint-every", "3000", "--resume"), cwd=ROOT))
    assert "resuming fem" in out
    _finished(run)

    assert len(_rows(straight)) > 50 and _rows(cut) == _rows(straight)
    a, b = (json.loads((d / "fem" / "summary.json").read_text()) for d in (straight, cut))
    assert a["F_1D_N"] == b["F_1D_N"] and a["steps"] == b["steps"] and a["energy"] == b["energy"]
    assert out.strip().splitlines()[-1].startswith("pile: F(1D) fem: ")


def test_triaxial_spread_over_two_ranks_sigterm_then_resume_equals_a_straight_run(tmp_path):
    """``mpirun -n 2 triaxial.py --spread-dem``: each confinement's DEM over both ranks. Cut by
    SIGTERM (mpirun hands it to both ranks; each saves its part of the cell, rank 0 the main
    file) and resumed, it writes the straight spread run's history byte for byte; against one
    rank, the same peak to 1 % and the same breaks to 5 % (the DEM's sums differ in order)."""
    mpirun = os.path.join(os.path.dirname(sys.executable), "mpirun")
    one = ["--confinements", "0.5", "--spread-dem"]

    def spread(out, *extra):
        return [mpirun, "-n", "2"] + _triaxial(out, tmp_path / "samples", *one, *extra)

    subprocess.run(
        _triaxial(tmp_path / "serial", tmp_path / "samples", *one), env=ENV, check=True, timeout=600
    )
    straight, cut = tmp_path / "straight", tmp_path / "cut"
    run = _start(spread(straight))
    _stopped_after_a_checkpoint(spread(cut, "--checkpoint-every", "600"), cut / "checkpoint.pkl")
    assert (
        not (cut / "summary.json").exists()
        and len(list(cut.glob("checkpoint.pkl.*.rank*of2"))) == 2
    )
    _finished(_start(spread(cut, "--checkpoint-every", "600", "--resume")))
    _finished(run)
    assert (cut / "history_0.5MPa.csv").read_bytes() == (
        straight / "history_0.5MPa.csv"
    ).read_bytes()
    s, c, r = (
        json.loads((d / "summary.json").read_text())["rows"][0]
        for d in (tmp_path / "serial", cut, straight)
    )
    assert c["q_peak"] == r["q_peak"] and c["broken"] == r["broken"]
    assert (
        abs(c["q_peak"] / s["q_peak"] - 1) < 0.01
        and abs(c["broken"] - s["broken"]) <= 0.05 * s["broken"]
    ), (c, s)
