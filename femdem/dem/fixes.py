"""Fixes: what acts on a scene besides its contacts, at fixed points of the step (after
LAMMPS' fix). A servo is one (``femdem.dem.Servo``), a dead load another (``DeadLoad``); a
new kind is one class in one module.

A fix has three hooks, called by the Simulation:

- ``install(sim)`` when it is added (``Simulation.add_fix``, or ``servos=`` / ``fixes=`` at
  construction): check that it fits the scene, and apply what it sets once;
- ``uninstall(sim)`` when it is taken out (``remove_fix``; ``remove_wall`` takes out the
  fixes on that wall): undo what ``install`` set;
- ``end_of_step(sim)`` after every step, in Python, for a fix whose ``between_steps`` is
  True. Such a fix makes the scene step one step per compiled call (slower); a fix with
  ``between_steps`` False does its work inside the compiled stepping (a servo with an
  ``Area``: ``Servo.arrays``) or needs none (a dead load lives in the grains' external
  force, which moves with them).
"""

import numpy as np

from ..errors import InputError, finite_array


class Fix:
    """Base class of fixes: override the hooks a fix needs (each does nothing here)."""

    name = "fix"
    between_steps = False  # True: ``end_of_step`` is called in Python after every step

    def walls(self):
        """The scene's walls this fix acts on or reads (``remove_wall`` takes the fix out with
        them)."""
        return ()

    def install(self, sim):
        pass

    def uninstall(self, sim):
        pass

    def end_of_step(self, sim):
        pass


def rows_of_ids(sim, ids, who):
    """The rows of the grains with original ids ``ids`` in ``sim`` (``sim.domain.rows_of_ids``),
    refused by name when one is not in the scene."""
    ids = np.asarray(ids, np.int64).reshape(-1)
    rows = np.full(ids.size, -1, np.int64)
    known = (ids >= 0) & (ids < sim.p.n)  # (a serial scene's ids are 0..n-1)
    rows[known] = sim.domain.rows_of_ids(ids[known])
    missing = ids[rows < 0]
    if missing.size:
        raise InputError(
            f"{who}: grain ids {missing[:5].tolist()} are not in the scene; give ids of its grains "
            "(Particles.ids)."
        )
    return rows


class DeadLoad(Fix):
    """A constant force on chosen grains (a surcharge, a point load), N.

    Parameters
    ----------
    ids : array of int, (k,)
        Original ids of the loaded grains (``Particles.ids``).
    forces : array, (k, 3) or (3,)
        The force on each grain, N (one vector: the same on all).
    name : str, optional
        For messages and reports.

    The force is added to the grains' external force (``Particles.f_ext``, which moves with
    them through reorders and between ranks) when installed and taken off when uninstalled;
    the ledger books its work as external work.
    """

    def __init__(self, ids, forces, name="dead load"):
        self.ids = np.asarray(ids, np.int64).reshape(-1)
        if np.unique(self.ids).size != self.ids.size:
            raise InputError(
                f"DeadLoad '{name}': 'ids' holds a grain twice; give each grain once with its "
                "whole force."
            )
        f = np.asarray(forces, float)
        f = np.broadcast_to(f, (self.ids.size, 3)) if f.shape == (3,) else f
        if f.ndim != 2 or f.shape[0] != self.ids.size:
            raise InputError(
                f"DeadLoad '{name}': 'forces' must be one vector (3,) or one per grain "
                f"({self.ids.size}, 3), got shape {f.shape}."
            )
        self.forces = finite_array(f"DeadLoad '{name}'", "forces", f, (3,)).copy()
        self.name = name

    def total(self):
        """The load's resultant, N (3,)."""
        return self.forces.sum(axis=0)

    def install(self, sim):
        sim.p.f_ext[rows_of_ids(sim, self.ids, f"DeadLoad '{self.name}'")] += self.forces

    def uninstall(self, sim):
        sim.p.f_ext[rows_of_ids(sim, self.ids, f"DeadLoad '{self.name}'")] -= self.forces
