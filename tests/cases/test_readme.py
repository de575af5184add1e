"""The README's examples run and its commands exist: each Python block runs to its printed
figure, and each command's script accepts every flag the README gives it (by its --help)."""

import os
import re
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
README = open(os.path.join(ROOT, "README.md")).read()
BLOCKS = re.findall(r"```python\n(.*?)```", README, re.S)


def commands():
    """Every command line the README gives: its code blocks' lines and the cases table's
    first column, as (script, flags)."""
    lines = re.findall(r"^\| `([^`]+)` \|", README, re.M)
    for block in re.findall(r"```\n(.*?)```", README, re.S):
        lines += [ln.split("#")[0].strip() for ln in block.splitlines()]
    found = {}
    for ln in lines:
        words = ln.split()
        scripts = [w for w in words if w.endswith(".py")]
        if not scripts:
            continue
        flags = {
            w.split("=")[0] for w in words[words.index(scripts[0]) + 1 :] if w.startswith("--")
        }
        found.setdefault(scripts[0], set()).update(flags)
    return found


def run(args, cwd, timeout):
    env = dict(os.environ, PYTHONPATH=ROOT, FEMDEM_PROGRESS="0")
    return subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


def test_the_readme_is_a_guide_not_a_notebook():
    assert len(README.splitlines()) <= 250
    assert len(BLOCKS) == 2
    assert "PHYSICS.md" not in README and "DESIGN.md" not in README


def test_every_readme_command_names_a_script_and_flags_it_has():
    found = commands()
    assert len(found) >= 12, sorted(found)
    for script, flags in sorted(found.items()):
        assert os.path.exists(os.path.join(ROOT, script)), script
        res = run([sys.executable, os.path.join(ROOT, script), "--help"], ROOT, 120)
        assert res.returncode == 0, (script, res.stderr[-2000:])
        for flag in flags - {"--help"}:
            assert re.search(rf"{re.escape(flag)}\b", res.stdout), (script, flag)


def test_the_dem_example_carries_the_grains_weight(tmp_path):
    res = run([sys.executable, "-c", BLOCKS[0]], tmp_path, 600)
    assert res.returncode == 0, res.stderr[-2000:]
    share = float(re.search(r"carries ([-\d.]+) of the weight", res.stdout).group(1))
    assert abs(share - 1.0) < 1e-3


def test_the_coupled_example_settles_as_the_continuum(tmp_path):
    res = run([sys.executable, "-c", BLOCKS[1]], tmp_path, 600)
    assert res.returncode == 0, res.stderr[-2000:]
    got, want = map(
        float, re.search(r"settlement ([-\d.e+]+) m, p/E z: ([-\d.e+]+) m", res.stdout).groups()
    )
    assert abs(got / want - 1.0) < 0.02
