"""Checkpoints: a run stopped, saved and resumed in a fresh process continues bit for bit
(a linear scene with servo walls, a bonded one with breaks); a failed write keeps the last
checkpoint; bad files are refused by name."""

import os
import pickle
import subprocess
import sys

import numpy as np
import pytest
from test_stepping import bonded_scene, linear_scene

from femdem.errors import InputError
from femdem.io import checkpoint

RESUME = """
import sys, numpy as np
from femdem.io import checkpoint
st = checkpoint.load(sys.argv[1])
sim = st["sim"]
sim.run(int(sys.argv[3]))
o = np.argsort(sim.p.ids)
bal = sim.energy_balance()
np.savez(sys.argv[2], x=sim.p.x[o], v=sim.p.v[o], w=sim.p.w[o], hist=sim.hist, nbr=sim.nbr,
         steps=sim.steps, time=sim.time, forces=np.array([wl.force for wl in sim.walls]),
         events=len(sim.broken_bonds()["time"]), ledger=np.array([bal[k] for k in sorted(bal)]),
         rows=np.array(st["rows"]))
"""


def _arrays(sim):
    o = np.argsort(sim.p.ids)
    bal = sim.energy_balance()
    return dict(
        x=sim.p.x[o],
        v=sim.p.v[o],
        w=sim.p.w[o],
        hist=sim.hist,
        nbr=sim.nbr,
        steps=sim.steps,
        time=sim.time,
        forces=np.array([wl.force for wl in sim.walls]),
        events=len(sim.broken_bonds()["time"]),
        ledger=np.array([bal[k] for k in sorted(bal)]),
    )


@pytest.mark.parametrize(
    "scene,n,m", [(linear_scene, 1200, 900), (bonded_scene, 700, 500)], ids=["linear", "bonded"]
)
def test_resumed_in_a_new_process_equals_the_straight_run(scene, n, m, tmp_path):
    straight = scene()
    straight.run(n + m)
    ref = _arrays(straight)
    sim = scene()
    sim.run(n)
    path = tmp_path / "run.ckpt"
    checkpoint.save(path, {"sim": sim, "rows": [1.0, 2.0]})
    out = tmp_path / "resumed.npz"
    res = subprocess.run(
        [sys.executable, "-c", RESUME, str(path), str(out), str(m)],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=600,
    )
    assert res.returncode == 0, res.stderr[-3000:]
    got = np.load(out)
    for k, v in ref.items():
        assert np.array_equal(got[k], v), k  # bit for bit
    assert list(got["rows"]) == [1.0, 2.0]
    if scene is bonded_scene:
        # bonds broke after the restart point too
        assert np.any(straight.broken_bonds()["time"] > sim.time)


def test_a_failed_write_keeps_the_last_checkpoint(tmp_path):
    path = tmp_path / "c.ckpt"
    checkpoint.save(path, {"step": 1})
    with pytest.raises((pickle.PicklingError, AttributeError, TypeError)):
        checkpoint.save(path, {"step": 2, "bad": lambda: None})
    assert checkpoint.load(path) == {"step": 1}
    assert os.listdir(tmp_path) == ["c.ckpt"]  # no temporary file left


def test_bad_checkpoints_are_refused_by_name(tmp_path):
    with pytest.raises(InputError, match="no file"):
        checkpoint.load(tmp_path / "none.ckpt")
    (tmp_path / "cut.ckpt").write_bytes(b"\x80\x05garbage")
    with pytest.raises(InputError, match="not a readable"):
        checkpoint.load(tmp_path / "cut.ckpt")
    with open(tmp_path / "other.ckpt", "wb") as fh:
        pickle.dump({"format": 99, "state": {}}, fh)
    with pytest.raises(InputError, match="format 99"):
        checkpoint.load(tmp_path / "other.ckpt")


def test_guard_rearmed_after_petsc_takes_sigterm_over():
    """PETSc installs a SIGTERM handler that aborts; rearm() puts the guard's back."""
    import subprocess
    import sys

    code = (
        "import os, signal, time\nfrom femdem.io.checkpoint import StopGuard\n"
        "g = StopGuard().__enter__()\nimport dolfinx_solver\nfrom petsc4py import PETSc\n"
        "PETSc.Vec().createSeq(2)\ng.rearm()\nos.kill(os.getpid(), signal.SIGTERM)\n"
        "time.sleep(0.2)\nprint('flag', g.stop)\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0 and "flag SIGTERM" in res.stdout, res.stderr[-2000:]


def test_a_triaxial_whose_step_is_outgrown_is_saved_and_resumes_with_a_smaller_step(tmp_path):
    """The network outgrows the fixed step (here: the bonds made four times stiffer mid-test and
    the list rebuilt at once): the test hands its state, marked, to the checkpoint and stops;
    the saved state resumes with the step re-derived and finishes."""
    import pickle

    from femdem.dem.softrock import SoftRock
    from femdem.dem.softrock.law import _E_BOND
    from femdem.errors import StepOutgrownError
    from femdem.problems.element_tests import TriaxialCell, rock_sample, triaxial

    rock = SoftRock().upscaled(2.0)
    sample = rock_sample(rock, [0.8e-3, 0.8e-3, 1.6e-3], 0.52, 0, str(tmp_path))
    cell = TriaxialCell(sample, rock)
    saved = []

    def stiffen(row):
        if len(saved) == 0 and row[0] > 0.002:
            cell.sim.law.params[_E_BOND] *= 4.0
            cell.sim.skin = 1e-12  # the next step rebuilds the list and re-derives the bound

    def checkpoint(state):
        if state.get("outgrown"):
            saved.append(pickle.dumps(state))

    with pytest.raises(StepOutgrownError, match="stable step fell"):
        triaxial(cell, 1e6, 0.006, 800.0, callback=stiffen, checkpoint=checkpoint)
    assert len(saved) == 1
    state = pickle.loads(saved[0])
    n_rows, dt_old = len(state["rows"]), state["cell"].sim.dt
    state["cell"].sim.skin = 0.2 * 2 * float(np.mean(state["cell"].sim.p.r))
    res = triaxial(state["cell"], 1e6, 0.006, 800.0, state=state)
    assert res["eps_a"][-1] >= 0.006 and len(res["eps_a"]) > n_rows
    assert state["cell"].sim.dt < dt_old and "outgrown" not in state


def test_an_option_added_since_the_checkpoint_counts_at_its_default(tmp_path):
    """A checkpoint written before a case gained an option resumes when that option is left at
    its default, and is refused by name when it is not (it was refused with an empty list of
    differences before)."""
    path = tmp_path / "c.ckpt"
    checkpoint.save(path, {"step": 1}, command={"seed": 0})
    defaults = {"seed": 0, "pile_E": None}
    assert checkpoint.load(path, {"seed": 0, "pile_E": None}, defaults) == {"step": 1}
    with pytest.raises(InputError, match="--pile-E None there, 10000000000.0 here"):
        checkpoint.load(path, {"seed": 0, "pile_E": 1e10}, defaults)
    with pytest.raises(InputError, match="--seed 0 there, 3 here"):
        checkpoint.load(path, {"seed": 3, "pile_E": None}, defaults)
