"""Element tests of the bonded soft rock (PHYSICS.md section 1): a bonded sample in a cell of
six frictionless plane walls, consolidated by servo control, then compressed isotropically
or sheared triaxially. Used by cases/isotropic.py and cases/triaxial.py and by the tests.

Choices where the issue is silent:
- The sample is a box (the paper's cylinder 1.2 x 2.4 becomes a 1.2 x 1.2 x 2.4 prism; the
  isotropic sample a cube): the sample generator fills boxes, and plane walls give the
  stresses on each axis directly.
- Isotropic compression after consolidation is strain-controlled (all walls move in at
  the same strain rate): a stress-controlled ramp could not show the stress loss of Fig. 1.
- Quasi-static loading with PFC's local damping 0.7, the authors' consolidation damping.
- Stresses are wall normal forces over the current face areas; strains are engineering
  strains from the wall positions (compression positive).
"""

import hashlib
import json
import os

import numpy as np

from ..dem import BondDamageLaw, Plane, Servo, Simulation
from ..dem.sample import Sample, radius_expansion
from ..dem.servo import Area, Length
from ..errors import InputError, StepOutgrownError, positive


def rock_sample(rock, size, porosity=0.52, seed=0, cache_dir=None):
    """A bonded sample of ``rock`` (a SoftRock) filling the box 0..size (m, 3 values) at
    ``porosity``, bonds installed at gap <= g_b. Kept as .npz in ``cache_dir`` (when given)
    under a name made from its parameters, so it is generated once."""
    size = np.asarray(size, float)
    key = json.dumps({"size": size.tolist(), "porosity": porosity, "seed": seed, "scale": rock.scale,
                      "psd": np.asarray(rock.psd, float).tolist(), "g_b": rock.g_b, "mu": rock.mu}, sort_keys=True)
    path = None
    if cache_dir:
        os.makedirs(cache_dir, exist_ok=True)
        path = os.path.join(cache_dir, "sample_" + hashlib.sha1(key.encode()).hexdigest()[:12] + ".npz")
        if os.path.exists(path):
            return Sample.load(path)
    s = radius_expansion(np.zeros(3), size, porosity, psd=rock.psd, scale=rock.scale, mu=rock.mu,
                         density=rock.density, seed=seed)
    s.install_bonds(rock.g_b)
    if path:
        s.save(path)
    return s


class TriaxialCell:
    """The sample between six frictionless walls (x0, x1, y0, y1, z0, z1) under the soft-rock
    law; ``far_field=False`` drops g_a. Stresses and strains are compression positive."""

    def __init__(self, sample, rock, far_field=True, local_damping=0.7, safety=0.5, **law_options):
        self.rock = rock
        lo, hi = sample.lo, sample.hi
        self.walls = []
        for a, name in enumerate("xyz"):
            e = np.eye(3)[a]
            self.walls += [Plane(lo, e, material={"mu": 0.0}, name=name + "0"),
                           Plane(hi, -e, material={"mu": 0.0}, name=name + "1")]
        self.law = BondDamageLaw(rock, far_field=far_field, **law_options)
        self.sim = Simulation(sample.particles(rock.density), self.law, self.walls, local_damping=local_damping,
                              safety=safety, initial_wall_overlap=1.0)
        self.bonds0 = self.sim.install_bonds(sample.bonds)
        self.sim.set_dt(None)
        self.L0 = self.lengths()

    def lengths(self):
        """Current cell dimensions (m, 3)."""
        return np.array([self.walls[2 * a + 1].point[a] - self.walls[2 * a].point[a] for a in range(3)])

    def area_of(self, a):
        """The area normal to axis ``a`` as the product of the other two cell lengths, read
        off the walls as they move (a servo Area)."""
        b, c = [q for q in range(3) if q != a]
        return Area(1.0, *(Length.gap(self.walls[2 * q], self.walls[2 * q + 1], q) for q in (b, c)))

    def areas(self):
        L = self.lengths()
        return np.array([L[1] * L[2], L[0] * L[2], L[0] * L[1]])

    def stresses(self):
        """Mean normal stress on each axis's two walls (Pa, compression positive)."""
        A = self.areas()
        return np.array([0.5 * (self.walls[2 * a].normal_force + self.walls[2 * a + 1].normal_force) / A[a]
                         for a in range(3)])

    def strains(self):
        """Engineering strains per axis since the reference lengths (compression positive)."""
        return 1.0 - self.lengths() / self.L0

    def broken(self):
        return self.bonds0 - self.sim.intact_bonds()

    def set_reference(self):
        self.L0 = self.lengths()

    def move(self, axes, rate):
        """Walls of ``axes`` move in at the strain rate ``rate`` (1/s, of the current length)."""
        L = self.lengths()
        for a in axes:
            v = 0.5 * rate * L[a]
            self.walls[2 * a].velocity = v * np.eye(3)[a]
            self.walls[2 * a + 1].velocity = -v * np.eye(3)[a]

    def servo(self, axes, target, vmax):
        """Servo control of the walls of ``axes`` to ``target`` (Pa); speed at most vmax (m/s)."""
        servos = []
        for a in axes:
            for w in (self.walls[2 * a], self.walls[2 * a + 1]):
                servos.append(Servo(w, target, area=self.area_of(a), relax=0.05, vmax=vmax))
        self.sim.servos = servos

    def consolidate(self, pressure, tol=0.01, max_steps=200000, check=200):
        """Servo all walls to ``pressure`` (Pa) until every axis is within ``tol`` of it
        (checked every ``check`` steps); returns the steps taken. Raises InputError when
        ``max_steps`` do not reach it."""
        positive("consolidate", "pressure", pressure)
        vmax = 2e-5 * self.rock.d00 / self.sim.dt   # at most 2e-5 d00 per step: walls that meet
        # the grains faster make the ledger (and the sample) ring
        self.servo(range(3), pressure, vmax)
        for k in range(0, max_steps, check):
            self.sim.run(check)
            if np.all(np.abs(self.stresses() / pressure - 1.0) < tol):
                self.sim.servos = []
                for w in self.walls:
                    w.velocity = np.zeros(3)
                return k + check
        raise InputError(f"consolidate: the walls did not reach {pressure:.4g} Pa within {max_steps} steps "
                         f"(stresses {self.stresses()} Pa); raise max_steps or lower the pressure.")


def isotropic(cell, pressure0, strain, rate, record_every=200, callback=None):
    """Consolidate to ``pressure0`` (Pa), then compress all axes at the strain rate ``rate``
    (1/s) to the volumetric strain ``strain``. Returns a dict of arrays: eps_v, p (Pa),
    broken (bonds), time (s)."""
    cell.consolidate(pressure0)
    cell.set_reference()
    V0 = float(np.prod(cell.lengths()))
    rows = []
    while True:
        cell.move(range(3), rate)
        cell.sim.run(record_every)
        ev = 1.0 - float(np.prod(cell.lengths())) / V0
        row = (ev, float(np.mean(cell.stresses())), cell.broken(), cell.sim.time)
        rows.append(row)
        if callback:
            callback(row)
        if ev >= strain:
            break
    a = np.array(rows)
    return {"eps_v": a[:, 0], "p": a[:, 1], "broken": a[:, 2], "time": a[:, 3]}


def triaxial(cell, confinement, strain, rate, record_every=200, callback=None, state=None, checkpoint=None):
    """Consolidate to ``confinement`` (Pa), then shorten z at the strain rate ``rate`` (1/s)
    to the axial strain ``strain`` with the x and y walls under servo control at the
    confinement. Returns a dict of arrays: eps_a, q = sigma_z - (sigma_x + sigma_y)/2 (Pa),
    eps_v, broken, time.

    Resumable: ``checkpoint(state)``, when given, is called after each recorded row with the
    test's whole state (a dict holding the cell and the rows so far; picklable), and
    ``state`` — such a dict, loaded back — continues the test where it was saved. When the
    network outgrows the fixed step (StepOutgrownError), ``checkpoint`` is called with the
    state marked "outgrown" (the caller saves it and stops; the error is raised again if it
    returns), and a state so marked resumes with the step re-derived (safety x the new bound)."""
    if state is not None and state.pop("outgrown", None):
        state["cell"].sim.set_dt(None)
    if state is None:
        cell.consolidate(confinement)
        cell.set_reference()
        state = {"cell": cell, "V0": float(np.prod(cell.lengths())), "rows": []}
        cell.servo((0, 1), confinement, 10.0 * rate * float(cell.lengths().max()))
    cell, V0, rows = state["cell"], state["V0"], state["rows"]
    while not rows or rows[-1][0] < strain:
        cell.move((2,), rate)
        try:
            cell.sim.run(record_every)
        except StepOutgrownError as e:
            if checkpoint:
                state["outgrown"] = str(e)
                checkpoint(state)
            raise
        s, e = cell.stresses(), cell.strains()
        ev = 1.0 - float(np.prod(cell.lengths())) / V0
        row = (e[2], s[2] - 0.5 * (s[0] + s[1]), ev, cell.broken(), cell.sim.time)
        rows.append(row)
        if callback:
            callback(row)
        if checkpoint:
            checkpoint(state)
    a = np.array(rows)
    return {"eps_a": a[:, 0], "q": a[:, 1], "eps_v": a[:, 2], "broken": a[:, 3], "time": a[:, 4]}


def softening_index(q):
    """(peak - final) / peak of a deviatoric stress curve: > 0 softening, ~0 or below hardening."""
    q = np.asarray(q, float)
    peak = float(q.max())
    return (peak - float(q[-1])) / peak if peak > 0 else 0.0
