"""The pile's history: one row of forces, energies and checks per record (``PileRecorder``),
and what is read off the rows afterwards (``force_at``, ``mean_force``).

Forces are for the full pile (the sector's times 360 / angle), compression positive; depths
are the cone shoulder's below the rock's initial surface, in pile diameters D."""

import math

import numpy as np
from mpi4py import MPI

from ..dem.particles import DRIVEN
from .pile_scene import mean_over_depth


class PileRecorder:
    """The rows of one pile run and the checks made with each.

    Parameters
    ----------
    scene : femdem.problems.pile_scene.PileScene
        The run's scene.
    bonds0 : int
        The bonds the rock had before jacking (the rows count the broken ones from it).
    tip0, surface0, z_top : float
        The pile tip's height at the start, the rock's surface near the axis and the rock's
        initial top (m).
    comm : mpi4py communicator
        The run's ranks; with ``spread`` the DEM is spread over them and each row is a
        collective sum or maximum over their grains (else rows are made on rank 0 alone).
    coupling, overlap : femdem.coupling.Coupling and Overlap, or None (all-DEM)
        The far field's coupling and its shell.
    log : callable
        Where the warning of grains in the shell goes (rank 0's print)."""

    def __init__(
        self,
        scene,
        bonds0,
        tip0,
        surface0,
        z_top,
        comm,
        spread=False,
        coupling=None,
        overlap=None,
        log=print,
    ):
        self.scene, self.bonds0, self.tip0, self.surface0, self.z_top = (
            scene,
            bonds0,
            tip0,
            surface0,
            z_top,
        )
        self.comm, self.spread, self.cp, self.overlap, self.log = (
            comm,
            spread,
            coupling,
            overlap,
            log,
        )
        self.rows = []
        self.warned_shell = False
        self.overlap_max = 0.0  # deepest pile-grain overlap seen at a row, m

    def state(self):
        """What a restart needs (the rows, the flags), a picklable dict."""
        return {
            "rows": [dict(r) for r in self.rows],
            "warned_shell": self.warned_shell,
            "overlap_max": self.overlap_max,
        }

    def load(self, st):
        """Take back a ``state()`` (also the run state's own keys of the same names)."""
        self.rows = [dict(r) for r in st["rows"]]
        self.warned_shell, self.overlap_max = st["warned_shell"], st["overlap_max"]

    def _max(self, v):
        return self.comm.allreduce(v, op=MPI.MAX) if self.spread else v

    def _sum(self, v):
        return self.comm.allreduce(v) if self.spread else v

    def shoulder_depth(self, pile):
        """Depth of the cone shoulder below the initial surface, m (negative above it)."""
        return self.surface0 - (float(pile.point[2]) + self.scene.cone_height())

    def shell_displacement(self):
        """Largest displacement of a shell grain since the coupling started, in d50 S."""
        if self.cp is None:
            return 0.0
        most = float(
            np.linalg.norm(self.cp.port.positions() - self.cp.X_S, axis=1).max(initial=0.0)
        )
        return self._max(most) / self.scene.d50

    def free_grains_in_shell(self, sim):
        """Free grains other than the shell's own whose centre is more than half-way into the
        shell (the DEM zone is too small; grains at the core's edge step over its boundary by a
        hair all the time), below the rock's initial top (a grain thrown up over the shell is in
        the air, not in it)."""
        if self.overlap is None:
            return 0
        p, n = sim.p, sim.domain.owned_rows()
        free = (p.flags[:n] & DRIVEN) == 0
        if self.cp is not None:  # (the bridging shell's own grains are free too: tied, not driven)
            free[self.cp.port.rows()] = False
        inside = (self.overlap.depth(p.x[:n]) > 0.5 * self.overlap.thickness) & (
            p.x[:n, 2] < self.z_top
        )
        return self._sum(int(np.sum(free & inside)))

    def record(self, sim, pile, cont_energy=0.0, wall_s=0.0):
        """One history row of ``sim`` (the rock) and ``pile`` (its wall), rank 0 (spread: every
        rank, collective); ``cont_energy``: the far field's kinetic + strain energy (J),
        ``wall_s`` the run's wall time so far (s)."""
        sc = self.scene
        full = 1.0 / sc.fraction
        tip, total = full * pile.tip_force[2], full * pile.force[2]
        qb = tip / (math.pi * sc.diameter**2 / 4)
        L = sim.energy_balance()
        row = {
            "time_s": sim.time,
            "pile_disp_m": self.tip0 - float(pile.point[2]),
            "shoulder_depth_D": self.shoulder_depth(pile) / sc.diameter,
            "F_tip_N": tip,
            "F_shaft_N": total - tip,
            "F_total_N": total,
            "q_b_Pa": qb,
            "F_radial_N": float(np.hypot(pile.force[0], pile.force[1])),
            "bonds_broken": self.bonds0 - sim.intact_bonds(),
            "inertial_number": sc.inertial_number(max(qb, sc.p0)),
            "kinetic_J": L["kinetic_translation"] + L["kinetic_rotation"],
            "strain_J": L["strain"],
            "dissipated_J": L["dissipated"],
            "pile_work_J": L["work_walls"],
            "continuum_J": cont_energy,
            "shell_disp_d50": self.shell_displacement(),
            "contacts_pile": pile.contacts,
            "wall_s": wall_s,
        }
        self.rows.append(row)
        n = sim.domain.owned_rows()
        self.overlap_max = max(
            self.overlap_max,
            self._max(float(np.max(pile.overlap_check(sim.p.x[:n], sim.p.r[:n]), initial=0.0))),
        )
        n_in = self.free_grains_in_shell(sim)
        if n_in and not self.warned_shell:
            self.warned_shell = True
            self.log(
                f"pile: WARNING {n_in} free grains have entered the coupling shell at shoulder "
                "depth "
                f"{row['shoulder_depth_D']:.2f} D: the DEM zone is too small (raise "
                "dem_radius/dem_depth)."
            )
        return row


def force_at(rows, depth_D=1.0):
    """(Total pile force, N, full pile, when the shoulder is ``depth_D`` below the surface
    (interpolated), that depth), or the force and depth at the deepest row."""
    z = np.array([r["shoulder_depth_D"] for r in rows])
    F = np.array([r["F_total_N"] for r in rows])
    if z.max() < depth_D:
        return float(F[-1]), float(z.max())
    return float(np.interp(depth_D, z, F)), float(depth_D)


def mean_force(rows, lo_D=0.0, hi_D=1.0, column="F_total_N"):
    """Mean of a history column (default the total pile force, N, full pile) over shoulder
    depths lo_D..hi_D (D, cut at the deepest row), from the rows interpolated on a uniform
    depth grid: at coarse S the force at one depth jumps with single grain failures, the mean
    over a diameter does not."""
    z = np.array([r["shoulder_depth_D"] for r in rows])
    F = np.array([r[column] for r in rows])
    return mean_over_depth(z, F, lo_D, min(hi_D, float(z.max())))
