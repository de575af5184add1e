"""Arguments a user may mistype are refused by name before any work: a non-zero exit, a
message naming the flag, no traceback, and an existing results folder left as it was."""

import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

REFUSED = [
    ("pile.py", ["--smoke", "--p0", "-5"], "--p0"),
    ("pile.py", ["--smoke", "--p0", "nan"], "--p0"),
    ("pile.py", ["--smoke", "--depth", "inf"], "--depth"),
    ("pile.py", ["--smoke", "--preset", "paper"], "--preset"),
    ("triaxial.py", ["--smoke", "--strain", "-0.1"], "--strain"),
    ("triaxial.py", ["--scale", "0.01"], "--scale"),  # 2e9 grains: refused before allocating
    ("triaxial.py", ["--rate", "0"], "--rate"),
    ("triaxial.py", ["--smoke", "--porosity", "1.2"], "--porosity"),
    ("isotropic.py", ["--smoke", "--scale", "0.001"], "--scale"),
    ("isotropic.py", ["--smoke", "--p0", "-1"], "--p0"),
]


def _run(script, args, out):
    return subprocess.run(
        [sys.executable, os.path.join(ROOT, "cases", script), *args, "--out", out],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )


@pytest.mark.parametrize(
    "script,args,flag", REFUSED, ids=[f"{s}{' '.join(a)}" for s, a, _ in REFUSED]
)
def test_a_bad_argument_is_refused_by_name_and_nothing_written_is_lost(
    tmp_path, script, args, flag
):
    out = tmp_path / "results"
    out.mkdir()
    (out / "summary.json").write_text('{"kept": true}')
    res = _run(script, args, str(out))
    assert res.returncode != 0, res.stdout[-2000:]
    assert "Traceback" not in res.stderr, res.stderr[-3000:]
    assert flag in res.stderr.strip().splitlines()[-1], res.stderr[
        -2000:
    ]  # the message, not the usage above it
    assert (
        sorted(os.listdir(out)) == ["summary.json"]
        and (out / "summary.json").read_text() == '{"kept": true}'
    )


def test_an_out_folder_that_cannot_be_made_is_named(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    res = _run("demo_box.py", ["--smoke"], str(blocker / "results"))
    assert res.returncode != 0 and "Traceback" not in res.stderr
    assert "--out" in res.stderr and "cannot be made" in res.stderr, res.stderr[-2000:]


BLOW_UP = """
from mpi4py import MPI
from femdem.io.case import Case
from stepping_scenes import settled_column
case = Case("unstable", "a scene stepped at 4x its stable step", comm=MPI.COMM_WORLD)
case.add_checkpoint_options()
args = case.parse()
probe = settled_column()
sim = settled_column(dt=4.0 * probe.dt_stable, allow_unstable_dt=True)
ckpt, _ = case.checkpoints()
ckpt.write({"sim": sim}, sim.steps)   # a checkpoint before the run goes wrong
sim.run(20_000)
"""


def test_a_blow_up_ends_a_case_with_the_grain_the_cause_and_the_checkpoint_kept(tmp_path):
    script = tmp_path / "unstable.py"
    script.write_text(BLOW_UP)
    # (the shared test scenes, as pytest's pythonpath gives them to the tests)
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join(
            [os.path.join(ROOT, "tests", "shared"), os.environ.get("PYTHONPATH", "")]
        ),
    }
    res = subprocess.run(
        [sys.executable, str(script), "--out", str(tmp_path / "out")],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
        env=env,
    )
    assert res.returncode == 1 and "Traceback" not in res.stderr, res.stderr[-2000:]
    assert (
        "energy blow-up at step" in res.stderr
        and "first grain id" in res.stderr
        and "likely cause the step" in res.stderr
    )
    kept = tmp_path / "out" / "checkpoint.pkl"
    assert f"from step 0 before it, is kept at {kept}" in res.stderr
    from femdem.io.checkpoint import load

    assert load(str(kept))["sim"].steps == 0


def test_resume_with_nothing_to_resume_is_refused_first(tmp_path):
    res = _run("pile.py", ["--smoke", "--resume"], str(tmp_path / "empty"))
    assert res.returncode != 0 and "Traceback" not in res.stderr
    assert "--resume: no checkpoint under --out" in res.stderr
    assert not (tmp_path / "empty" / "fem").exists()  # refused before the run's folder was made


def test_a_checkpoint_resumes_only_under_the_options_that_made_it(tmp_path):
    from femdem.errors import InputError
    from femdem.io.checkpoint import load, save

    path = str(tmp_path / "checkpoint.pkl")
    save(path, {"steps": 3}, {"rate": 50.0, "size": 1.2})
    assert load(path, {"rate": 50.0, "size": 1.2}) == {"steps": 3} and load(path) == {"steps": 3}
    with pytest.raises(
        InputError, match=r"--rate 50.0 there, 25.0 here; resume with the same options"
    ):
        load(path, {"rate": 25.0, "size": 1.2})
