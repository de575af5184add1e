"""The scene of shared/peers/liggghts_box.in, built in femdem, and a runner for the deck itself.

46,208 spheres (d = 1 mm, density 2500) on a simple-cubic lattice of 1.02 mm collapse under
gravity in a 40 x 40 mm box open at the top; linear spring-dashpot contacts with tangential
history (kn = kt = 200 N/m, gamma_n = gamma_t = 2000 1/s times the effective mass, mu 0.5),
the same law on the five walls; steps of 1e-5 s.
"""

import os
import re
import shutil
import subprocess
import tempfile

import numpy as np

from ..dem import LinearLaw, Particles, Plane, Simulation

SPACING = 0.00102
BOX = 0.04


def lattice(n_xy=38, n_z=32):
    """Lattice points of the deck's 'create_atoms' (38 x 38 x 32 at full size)."""
    ix = (np.arange(n_xy) + 1) * SPACING
    iz = (np.arange(n_z) + 1) * SPACING
    X, Y, Z = np.meshgrid(ix, ix, iz, indexing="ij")
    return np.c_[X.ravel(), Y.ravel(), Z.ravel()]


def build(n_xy=38, n_z=32, threads=None, parallel=None, comm=None):
    """The femdem Simulation of the deck (full size by default); ``parallel`` as Simulation's;
    with ``comm``, a DistributedSimulation over its ranks."""
    x = lattice(n_xy, n_z)
    p = Particles(x, 0.0005, density=2500.0)
    law = LinearLaw(kn=200.0, ks=200.0, gamma_n=2000.0, gamma_t=2000.0, mu=0.5)
    L = box_size(n_xy)
    walls = [
        Plane([0, 0, 0], [1, 0, 0], name="x0"),
        Plane([L, 0, 0], [-1, 0, 0], name="x1"),
        Plane([0, 0, 0], [0, 1, 0], name="y0"),
        Plane([0, L, 0], [0, -1, 0], name="y1"),
        Plane([0, 0, 0], [0, 0, 1], name="floor"),
    ]
    opts = dict(gravity=(0, 0, -9.81), dt=1e-5, skin=0.0002, threads=threads, parallel=parallel)
    if comm is not None:
        from ..dem.distributed import DistributedSimulation

        return DistributedSimulation(comm, p if comm.rank == 0 else None, law, walls, **opts)
    return Simulation(p, law, walls, **opts)


def find_deck():
    """Path of the peer deck in shared/peers, or None."""
    here = os.path.dirname(os.path.abspath(__file__))
    for up in ("../../..", "../../../.."):
        cand = os.path.normpath(os.path.join(here, up, "shared", "peers", "liggghts_box.in"))
        if os.path.exists(cand):
            return cand
    return None


def box_size(n_xy):
    """Side of the box (m): the deck's 40 mm at full size, one spacing beyond the lattice
    otherwise."""
    return BOX if n_xy == 38 else (n_xy + 1) * SPACING + 0.0002


def sized_deck(text, n_xy, n_z):
    """The deck with its lattice region cut to n_xy x n_xy x n_z points and the box walls
    moved in as ``build`` does (the full deck unchanged)."""
    if (n_xy, n_z) == (38, 32):
        return text
    L = box_size(n_xy)
    hi_xy, hi_z = n_xy * SPACING + 0.0004, n_z * SPACING + 0.0004
    text = text.replace(
        "region lat block 0.0006 0.0394 0.0006 0.0394 0.0006 0.0330 units box",
        f"region lat block 0.0006 {hi_xy:.6g} 0.0006 {hi_xy:.6g} 0.0006 {hi_z:.6g} units box",
    )
    text = text.replace("xplane 0.04", f"xplane {L:.6g}").replace("yplane 0.04", f"yplane {L:.6g}")
    return text.replace(
        "region box block 0 0.04 0 0.04 0 0.08", f"region box block 0 {L:.6g} 0 {L:.6g} 0 0.08"
    )


def run_liggghts(deck, nprocs=1, n_xy=38, n_z=32, grid=None):
    """Run the deck with LIGGGHTS (its lattice cut to n_xy x n_xy x n_z points), adding a
    contact count to its thermo output; ``grid`` (e.g. (2, 1, 1)): LIGGGHTS' processor grid
    (its default splits the 80 mm tall box along z, leaving the upper rank without grains).

    Returns a dict with the timed (second) run's loop time (s), particle-steps/s and the
    final number of touching particle pairs, or None when the binary is not installed.
    """
    exe = shutil.which("liggghts") or shutil.which("lmp_liggghts")
    if exe is None:
        return None
    text = sized_deck(open(deck).read(), n_xy, n_z)
    if grid is not None:
        text = text.replace(
            "boundary f f f", "boundary f f f\nprocessors " + " ".join(str(int(g)) for g in grid)
        )
    text = text.replace(
        "thermo_style custom step atoms c_ke",
        "compute cc all contact/atom\ncompute csum all reduce sum c_cc\n"
        "thermo_style custom step atoms c_ke c_csum",
    )
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "in.box")
        open(path, "w").write(text)
        cmd = [exe, "-in", path, "-log", os.path.join(tmp, "log")]
        # the launcher of the MPI LIGGGHTS was built with (not a venv's mpirun that may come first)
        mpirun = os.path.join(os.path.dirname(exe), "mpirun")
        if nprocs > 1 and os.path.exists(mpirun):
            cmd = [mpirun, "--allow-run-as-root", "-np", str(nprocs)] + cmd
        subprocess.run(cmd, cwd=tmp, check=True, capture_output=True, text=True)
        log = open(os.path.join(tmp, "log")).read()
    loops = re.findall(
        r"Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms", log
    )
    t, procs, steps, atoms = loops[-1]
    rows = re.findall(r"^\s*(\d+)\s+(\d+)\s+([0-9.eE+-]+)\s+([0-9.eE+-]+)\s*$", log, re.M)
    csum = float(rows[-1][3])
    return {
        "loop_time_s": float(t),
        "procs": int(procs),
        "steps": int(steps),
        "atoms": int(atoms),
        "particle_steps_per_s": int(steps) * int(atoms) / float(t),
        "contact_pairs": csum / 2.0,
    }  # contact/atom counts each pair on both atoms
