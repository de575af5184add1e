"""Coupled DEM-continuum stepping: the driver behind both handshakes.

Sign convention at this boundary: the DEM's ``Particles.f`` is the force the rest of the DEM
(contacts) exerts on a particle, in N; a driven shell particle hands exactly that force on to
the continuum as a point force at its centre (the continuum layer is tension-positive, but
point forces are plain vectors, so no sign changes). Displacements in m, times in s.

Layer handshake (PFC-FLAC style), dynamic continuum, continuum step = n DEM steps:
  1. DEM step at time T: contact forces at T, including the forces f_S(T) on the shell.
  2. The continuum takes f_S(T) (or the mean over the last n DEM steps, ``exchange="average"``)
     as point forces through G^T and advances from T to T + n dt.
  3. The shell particles follow the continuum: x_S(T + j dt) = X_S + G u(T) + j dt G v(T + n dt/2)
     for j = 1..n, the continuum kinematics interpolated linearly in time; DEM steps 2..n run.
Quasi-static continuum: the DEM runs n steps with the shell moving linearly to the last
continuum solution, then the continuum solves with the shell forces (optionally relaxed).

Bridging handshake (bridging domain / Arlequin), dynamic continuum only: the continuum's
stiffness and mass are scaled by the ramp w (Overlap.ramp), the shell particles' masses and
their contacts by 1 - w (Particles.share), and each shell particle's velocity is tied to
the continuum velocity at its centre, v_i = (G v)_i, by a multiplier Lambda_i (N) that acts
on the continuum as +G^T Lambda and on the particle as -Lambda. Per continuum step T -> T + Dt
(Dt = n dt):
  1. DEM sub-step 1 without the tie gives the shell's force F_S(T); its trial velocity over
     the whole continuum step is v_d* = v_S + Dt F_S / m_d (for n = 1, the plain trial).
  2. The continuum advances with the tie: given its trial velocity v_c* at the shell, Lambda
     solves (Dt M_d^-1 + G (M + Dt C)^-1 G^T Dt) Lambda = v_d* - G v_c* (CG, matrix-free
     through Continuum.mobility), so that after the step both sides move with one velocity V.
  3. The shell particles are set to V after every DEM sub-step (Simulation.constrain books
     the impulse). For n = 1 this is the exact multiplier scheme; for n > 1 the shell force
     changes over the sub-steps, the impulses the DEM takes differ from -Dt Lambda, and the
     difference is handed to the continuum in the next step, so that momentum is conserved.
With ``tie="penalty"`` the shell grains are instead held to the continuum by springs
k_i = penalty m_d,i / Dt^2 on the position gap g_i = x_i - X_i - (G u)_i (explicit forces:
+k g at the step's start on the continuum, -k g at each DEM sub-step on the grain, the same
impulse bookkeeping); the springs' energy is part of the coupled ledger.

MPI: the DEM lives on rank 0 (``sim`` may be None elsewhere); the continuum is collective.
Each rank hands the continuum the points of the shell grains it holds (rank 0: all of them)
and gets back their displacements and velocities: the back-end routes each point to the rank
holding its cell, so no shell array is the same on every rank; sums over the shell (works,
the multiplier solve's products) are added over the ranks.
"""

import time

import numpy as np
from mpi4py import MPI

from ..continuum.base import Route
from ..dem import stepper as ST
from ..errors import InputError, check_known, positive
from ..io import records
from ..timing import Timer
from . import fused
from .overlap import Overlap
from .port import DEMPort, EmptyPort

_HANDSHAKES = ("layer", "bridging")
_EXCHANGES = ("sample", "average")
_TIES = ("multiplier", "penalty")


class Coupling:
    """A DEM ``sim`` coupled to a ``continuum`` through an ``overlap``.

    Parameters
    ----------
    sim : femdem.dem.Simulation or DistributedSimulation
        The DEM zone (on rank 0; a DistributedSimulation spread over the coupling's ranks).
    continuum : femdem.continuum.Continuum
        The far field (``FEMContinuum`` or ``FDMContinuum``).
    overlap : femdem.coupling.Overlap
        The shell where the two meet.
    handshake : "layer" or "bridging", optional
        Forces one way and displacements the other, or blended energies tied in the shell
        (dynamic continuum only; module doc). Default "layer".
    n_sub : int, optional
        DEM steps per continuum step (None: the largest integer that keeps the continuum step
        below ``safety`` times its stable step; for the layer handshake the stable step of the
        continuum with the shell's contact springs on it, ``omega_shell``).
    exchange : "sample" or "average", optional
        The shell force at the continuum step's start, or the mean over its n DEM steps handed
        to the next continuum step (default "sample").
    subtract_initial : bool, optional
        Hand over shell forces relative to the first step's (a pre-stressed DEM against a
        stress-free continuum; default True).
    relaxation : float, optional
        Factor on the continuum update in quasi-static mode, 0 < r <= 1 (default 1).
    safety : float, optional
        Fraction of the stable steps taken (default 0.9).
    solve_options : dict, optional
        Passed to the continuum's ``solve()`` (e.g. the FDM's ``tol``).
    fit_dt : bool, optional
        Set the DEM step to ``safety`` times the smaller of its stable step (after the
        bridging shares are applied) and the continuum's stable step over ``n_sub`` (with
        ``n_sub`` None: over the most DEM stable steps that step holds, so that the DEM keeps
        safety x its own stable step and the continuum steps once per n of them).
    cg_tol : float, optional
        Relative residual of the multiplier solve (the tie holds to that fraction of the
        velocity gap it closes; default 1e-9).
    tie : "multiplier" or "penalty", optional
        Bridging: exact velocity ties, or position springs of stiffness ``penalty`` m_d / Dt^2
        per grain.
    penalty : float, optional
        0 < penalty <= 0.5 (default 0.5).
    comm : MPI communicator, optional
        The ranks that step the coupled scene together (default the continuum's).
    timer : femdem.timing.Timer, optional
        A timer to book the phases into (default its own).
    pad : float, optional
        Shell centres outside the continuum by at most this much, m (a grain of a free surface
        standing a little above the mesh's top), are tied to the nearest cell, the field
        extrapolated from it (default 0).
    mass_scaling : float, optional
        Layer handshake, dynamic continuum: cap the shell's contact springs' frequency at
        ``mass_scaling`` x the continuum's own (2 / its stable step) by raising the lumped mass
        of the far-field nodes they load where it is too light (selective mass scaling, once,
        at construction: ``Continuum.raise_mass``), so that a few light nodes under the shell do
        not set the continuum's step. The kg added and the mass those nodes had are kept in
        ``added_mass``. Default None: no scaling.

    Attribute ``compiled`` (default True): the layer handshake's dynamic steps with the sampled
    exchange, on one rank, run between callbacks as one compiled loop (``coupling.fused``);
    False keeps them in Python, the reference it is tested against.
    """

    compiled = True

    def __init__(
        self,
        sim,
        continuum,
        overlap,
        handshake="layer",
        n_sub=None,
        exchange="sample",
        subtract_initial=True,
        relaxation=1.0,
        safety=0.9,
        solve_options=None,
        fit_dt=False,
        cg_tol=1e-9,
        tie="multiplier",
        penalty=0.5,
        comm=None,
        timer=None,
        pad=0.0,
        mass_scaling=None,
    ):
        # the coupling lives on its continuum's communicator (every rank of it calls step)
        own = getattr(continuum, "comm", None)
        self.comm = comm if comm is not None else own
        if self.comm is None:
            raise InputError(
                "Coupling: no communicator: pass comm= (the ranks that step the coupled scene "
                "together) or a continuum that has one (its .comm)."
            )
        if (
            comm is not None
            and own is not None
            and comm.Compare(own) not in (MPI.IDENT, MPI.CONGRUENT)
        ):
            raise InputError(
                "Coupling: 'comm' must hold the same ranks as the continuum's communicator; "
                "leave it out to use the continuum's."
            )
        self.rank0 = self.comm.rank == 0
        check_known("Coupling handshake", [handshake], _HANDSHAKES)
        check_known("Coupling exchange", [exchange], _EXCHANGES)
        check_known("Coupling tie", [tie], _TIES)
        if not 0.0 < penalty <= 0.5:
            raise InputError(
                "Coupling: 'penalty' must lie in (0, 0.5] (spring stiffness over m_d / Dt^2), got "
                f"{penalty}."
            )
        self.tie, self.penalty = tie, float(penalty)
        if not isinstance(overlap, Overlap):
            raise InputError("Coupling: 'overlap' must be a femdem.coupling.Overlap.")
        if not 0.0 < relaxation <= 1.0:
            raise InputError(f"Coupling: 'relaxation' must lie in (0, 1], got {relaxation}.")
        if self.rank0 and sim is None:
            raise InputError("Coupling: rank 0 must hold the DEM Simulation.")
        # a DistributedSimulation over the same ranks: each rank's port holds its own shell grains
        self.spread = self.comm.bcast(sim.domain.spread if self.rank0 else None, root=0)
        if self.spread and not self.comm.allreduce(
            getattr(sim, "comm", None) is not None
            and sim.comm.Compare(self.comm) in (MPI.IDENT, MPI.CONGRUENT),
            op=MPI.LAND,
        ):
            raise InputError(
                "Coupling: a DistributedSimulation must be spread over the coupling's ranks "
                "(the continuum's communicator), each rank passing its part."
            )
        if self.comm.bcast(bool(getattr(sim, "auto_dt", False)) if self.rank0 else None, root=0):
            raise InputError(
                "Coupling: the DEM's step is automatic (dt='auto') and would change under the "
                "continuum's sub-cycling; fix it first (Simulation.set_dt(None) or a value)."
            )
        # sim: the caller's; the coupling uses the port
        self.sim, self.c, self.overlap = sim, continuum, overlap
        self.port = DEMPort(sim) if self.rank0 or self.spread else EmptyPort()
        self.handshake, self.exchange = handshake, exchange
        self.subtract_initial, self.relaxation = bool(subtract_initial), float(relaxation)
        self.dynamic = continuum.mode == "dynamic"
        self.bridging = handshake == "bridging"
        if self.bridging and not self.dynamic:
            raise InputError(
                "Coupling: the 'bridging' handshake ties velocities and needs a continuum in "
                "mode='dynamic'; use handshake='layer' for a quasi-static continuum."
            )
        if mass_scaling is not None:
            mass_scaling = positive("Coupling", "mass_scaling", mass_scaling)
            if self.bridging or not self.dynamic:
                raise InputError(
                    "Coupling: 'mass_scaling' caps the layer handshake's shell springs on a "
                    "dynamic continuum; leave it None for the bridging handshake or a "
                    "quasi-static continuum."
                )
        self.mass_scaling = mass_scaling
        self.added_mass = None  # (kg added, kg the loaded nodes had), from raise_mass
        self.cg_tol = positive("Coupling", "cg_tol", cg_tol)
        self.solve_options = dict(solve_options or {})
        # one timer with the DEM's on rank 0 (the DEM books its own phases there); ``timer``:
        # the one to book into on the other ranks (a case's over several couplings)
        self.timers = (
            sim.timers
            if (self.rank0 or self.spread) and isinstance(getattr(sim, "timers", None), Timer)
            else (timer if timer is not None else Timer())
        )

        port = self.port
        x = port.all_positions()
        shell = np.flatnonzero(overlap.in_shell(x))
        self.n_shell = self.comm.allreduce(int(shell.size))
        if self.n_shell == 0:
            raise InputError(
                "Coupling: no particle centre lies in the overlap shell; thicken the shell "
                "(Overlap 'thickness') or move the core boundary."
            )
        self.X_S = x[shell].copy()
        port.attach(shell, first_key=self.comm.exscan(int(shell.size)) or 0)
        # the per-shell values move with their grains (a spread DEM hands grains between ranks)
        self._shell_mass = self.uS = self.vS = self.f0 = self._f_kick = self._f_last = (
            self._lambda
        ) = None
        self._carry = None
        self._vb = self._gap = self._impulse = self._total = self._u_T = None  # (within a step)
        port.carry(self, self._CARRIED)
        self._pad = float(pad)
        self._seen = self._rebuilds()
        if self._scene(lambda: port.any_held(), MPI.LOR):
            port.detach()
            raise InputError(
                "Coupling: some shell particles are fixed or already driven; free them or move the "
                "shell."
            )
        continuum.set_weight(lambda X: (overlap.ramp if self.bridging else overlap.step)(X.T))
        t0 = time.perf_counter()
        self.emb = continuum.locate(self.X_S, pad=pad)
        self.timers["exchange"] += time.perf_counter() - t0
        if self.bridging:
            # the DEM's stable step with the shares applied (undone if a check below refuses)
            old = port.set_shares(1.0 - overlap.ramp(self.X_S))
        self._fit = (n_sub, bool(fit_dt), float(safety))  # how the steps were chosen (refit_steps)
        try:
            n = self._check_steps(port, continuum, n_sub, fit_dt, safety)
        except InputError:
            if self.bridging:
                port.restore(old)
            port.detach()
            raise
        # checks done: now mark the shell (nothing above
        # but the bridging shares has changed the DEM)
        self.balanced = None  # bridging with subtract_initial: the initial forces balanced out
        if not self.bridging:
            port.drive()
        self._follow()
        self._shell_mass = port.masses()
        if self.bridging and subtract_initial:
            self.balanced = self.comm.allreduce(port.balance_initial_forces())
        self.n = n
        self.uS = continuum.displacement_at(self.emb)  # G u at the current time
        self.vS = continuum.velocity_at(self.emb)  # G v at the last half step
        self.f0 = None
        self._f_kick = None
        self._f_last = None  # the shell's last contact forces (layer)
        self._lambda = None  # bridging: the last step's multipliers, N
        self._pre = None  # bridging: (Dt, the CG's Jacobi preconditioner)
        self.change = None  # static: the last cycle's change of the shell displacement, m
        # bridging: impulse owed to the continuum, N s
        self._carry = np.zeros((self.X_S.shape[0], 3))
        self.cg_iterations = 0
        self.steps = 0
        self.time = 0.0
        self.W_point = 0.0  # work of the shell forces on the continuum
        e = continuum.energy()
        self._e_c0 = e["kinetic"] + e["strain"] - e["work"] + e["dissipated"]
        # the strategy that takes this coupling's steps (the schemes at the end of this
        # module), chosen by its handshake, continuum mode and tie
        self.scheme = scheme_for(self)

    def _check_steps(self, port, continuum, n_sub, fit_dt, safety):
        """Set self.dt (the DEM step; chosen here with ``fit_dt``) and return n, the DEM steps
        per continuum step, checked against both stable steps; InputError names the fix."""
        if n_sub is not None and int(n_sub) < 1:
            raise InputError(f"Coupling: 'n_sub' must be a positive integer, got {n_sub}.")
        if self.mass_scaling is not None and self.added_mass is None:
            # once, on the network as built (a refit keeps these masses: the kinetic energy
            # books them from the start)
            omega = self.mass_scaling * 2.0 / continuum.stable_dt()
            self.added_mass = continuum.raise_mass(self.emb, port.shell_stiffness(), omega)
        if fit_dt:
            dt_c = continuum.stable_dt() if self.dynamic else np.inf
            if self.rank0 or self.spread:
                # n_sub None: as many DEM steps at their own stable step as the continuum's
                # stable step holds (the DEM step is then safety x its own, as is the
                # continuum's n dt)
                stable = port.dt_stable
                if self.spread:  # (every rank takes the same step)
                    stable = self.comm.allreduce(stable, op=MPI.MIN)
                fit = n_sub
                if fit is None:
                    fit = max(1, int(np.floor(dt_c / stable))) if np.isfinite(dt_c) else 1
                port.set_dt(safety * min(stable, dt_c / int(fit)))
        dt_dem = self._scene(lambda: port.dt)
        if self._scene(lambda: bool(port.dt > port.dt_stable and not port.allows_unstable_dt)):
            raise InputError(
                "Coupling: the DEM's stable step (with the bridging shares, masses and contacts "
                "scaled by "
                f"1 - w) lies below its dt {dt_dem:.4g} s; lower dt (Simulation.set_dt) or pass "
                "fit_dt=True."
            )
        self.dt = dt_dem
        if not self.dynamic:
            return int(n_sub) if n_sub is not None else 50
        dt_c = continuum.stable_dt()
        most = int(np.floor(dt_c / dt_dem))
        if most < 1:
            raise InputError(
                f"Coupling: the DEM step {dt_dem:.4g} s exceeds the continuum's stable step "
                f"{dt_c:.4g} s; set the DEM's dt (Simulation.set_dt) to at most that."
            )
        if n_sub is None and not self.bridging:
            # the layer's shell forces are explicit over the whole continuum step, so the
            # shell's contact stiffness adds to the continuum's: the step must resolve both
            self.omega_shell = self._shell_frequency(port, dt_dem)
            dt_both = 2.0 / np.hypot(2.0 / dt_c, self.omega_shell)
            n = max(1, int(np.floor(safety * dt_both / dt_dem)))
        else:
            n = int(n_sub) if n_sub is not None else max(1, int(np.floor(safety * dt_c / dt_dem)))
        if n > most:
            raise InputError(
                f"Coupling: n_sub = {n} DEM steps of {dt_dem:.4g} s exceed the continuum's stable "
                f"step {dt_c:.4g} s; use n_sub <= {most}."
            )
        return n

    def refit_steps(self):
        """Choose the DEM step and the sub-cycling again, as at construction, for the network
        as it is now (collective): after the DEM's fixed step was outgrown, at the end of a
        coupled step. The DEM step becomes safety x its stable step (fit_dt: also within the
        continuum's); the continuum's step n dt changes with it (central differences take the
        new step from here, a first-order error at this one step). Returns (dt, n)."""
        n_sub, fit_dt, safety = self._fit
        if (self.rank0 or self.spread) and not fit_dt:
            self.port.set_dt(None)
        self.n = self._check_steps(self.port, self.c, n_sub, fit_dt, safety)
        return self.dt, self.n

    def _shell_frequency(self, port, dt, iterations=30):
        """Largest angular frequency (1/s) of the shell's contact springs acting on the
        continuum: sqrt of the top eigenvalue of K_s^1/2 G M^-1 G^T K_s^1/2 (K_s the shell
        grains' contact stiffness sums), by power iteration through the mobility (collective),
        raised by 10 % for the iteration's shortfall."""
        self._follow()
        k = port.shell_stiffness()
        sk = np.sqrt(k)[:, None]
        if not self.comm.allreduce(bool(np.any(sk)), op=MPI.LOR):
            return 0.0
        x = np.random.default_rng(0).standard_normal((k.size, 3))
        lam = 0.0
        for _ in range(iterations):
            y = sk * self.c.mobility(self.emb, sk * x, dt) / dt
            lam = self._dot(x, y) / self._dot(x, x)
            x = y / max(float(np.sqrt(self._dot(y, y))), 1e-300)
        return float(np.sqrt(1.1 * max(lam, 0.0)))

    def _scene(self, value, op=None):
        """A value of the whole DEM scene on every rank: ``value()`` on each rank of a spread
        DEM (combined by ``op`` over the ranks when given: each rank's is its part), else
        rank 0's, sent to the others."""
        if self.spread:
            v = value()
            return self.comm.allreduce(v, op=op) if op is not None else v
        return self.comm.bcast(value() if self.rank0 else None, root=0)

    def _rebuilds(self):
        return self.sim.rebuilds if self.spread else 0

    def _follow(self):
        """After DEM steps of a spread scene: when its list was rebuilt and a shell grain went
        to another rank, every rank locates its shell again (collective)."""
        if not self.spread or self.sim.rebuilds == self._seen:
            return
        self._seen = self.sim.rebuilds
        if self.comm.allreduce(bool(self.port.moved), op=MPI.LOR):
            t0 = time.perf_counter()
            self.emb = self.c.locate(self.X_S, pad=self._pad)
            self._pre = None
            self.timers["exchange"] += time.perf_counter() - t0
        self.port.moved = False

    def _book_continuum(self, t0, r0):
        """The time since ``t0`` as the continuum's, less the shell values' travel between
        ranks since the routes' clock read ``r0``, which is the exchange's."""
        moved = Route.seconds - r0
        self.timers["continuum"] += time.perf_counter() - t0 - moved
        self.timers["exchange"] += moved

    def _dot(self, a, b):
        """Sum over the shell of a * b, added over the ranks (each holds its own grains)."""
        mine = float(np.sum(a * b))
        return self.comm.allreduce(mine) if self.comm.size > 1 else mine

    def _largest(self, a):
        """Largest |a| over the shell of every rank (0 for none)."""
        mine = float(np.abs(a).max(initial=0.0))
        return self.comm.allreduce(mine, op=MPI.MAX) if self.comm.size > 1 else mine

    # ------------------------------------------------------------------ DEM side (its shell grains)
    def _dem_step(self, steps=1):
        """DEM steps (the shell moves at its prescribed velocity); returns the shell's contact
        forces at the last step's start, relative to the first step's if ``subtract_initial``."""
        if self.f0 is None and steps > 1:  # (the first step's forces are the reference)
            self._dem_step()
            steps -= 1
        self.port.run(steps)
        f = self.port.contact_forces(self._shell_mass)
        if self.f0 is None:
            self.f0 = f.copy() if self.subtract_initial else np.zeros_like(f)
        f -= self.f0
        self._f_last = f
        return f

    def _set_shell(self, v, x=None):
        """Prescribe the shell velocity; optionally move the shell to x now, booking the work
        of that move (with the last step's forces) in the DEM's ledger."""
        if x is not None:
            self.port.move_to(x, self._f_last + self.f0)
        self.port.set_velocity(v)

    # ------------------------------------------------------------------ stepping
    def step(self, n=1, until=None, ramp=None):
        """``n`` continuum steps (each n_sub DEM steps), stopping early as ``run`` does with
        ``until``, a wall brought up to speed by ``ramp`` as ``run`` does; returns the
        continuum steps taken (collective)."""
        return self.run(n, until=until, ramp=ramp)

    def run(self, nsteps, callback=None, every=1, until=None, ramp=None):
        """``nsteps`` continuum steps; ``callback(self)`` every ``every`` of them. ``until``: a
        function of no arguments read after each step on rank 0 (the value is sent to the
        other ranks, so every rank stops together); the run stops at the end of the first
        step after which it is true, or of the one after it where that step's last DEM
        sub-steps ran with the next one's first. Returns the steps taken (collective).

        The layer's dynamic steps with the sampled exchange run their DEM steps from one
        exchange to the next as one compiled call: the sub-steps after a step's exchange and
        the first of the next step (whose forces that exchange hands over) together.

        ``ramp``: a femdem.dem.walls.SpeedRamp (rank 0) whose wall has its velocity for the
        first step already; each later step sets it anew at its start while the wall is still
        short of its speed (those steps are not fused with the next one's first DEM step),
        as separate calls of one step each would."""
        fuse = callback is None and self.scheme.fuses and self.exchange == "sample"
        if ramp is not None and self.comm.size > 1:
            raise InputError(
                "Coupling.run: 'ramp' is taken on one rank only; on more ranks set the wall's "
                "velocity before each step's call."
            )
        ramping = ramp is not None and ramp.speed_at(self.sim.time) != ramp.speed
        cs = self._compiled_step() if fuse and nsteps > 0 else None
        if cs is not None:
            return self.scheme.run_compiled(cs, int(nsteps), until, ramp if ramping else None)
        total, k, first, stop = int(nsteps), 0, None, False
        while k < total:
            if k and ramping:
                ramping = ramp.apply(self.sim.time)
            ahead = fuse and k + 1 < total and not ramping
            if fuse:
                self.scheme.step(first, ahead)
                first = self._f_last if ahead else None
            else:
                self.scheme.step()
            k += 1
            if callback is not None and k % every == 0:
                callback(self)
            if until is not None and not stop and self._rank0_says(until):
                stop = True
                total = k + 1 if ahead else k  # (a step begun is finished)
        return k

    def _compiled_step(self):
        """The continuum's compiled step at the shell when the steps can run as one compiled
        loop (``compiled``, one rank, a DEM stepped whole by its compiled stepping, the first
        step taken: its forces are the reference), else None."""
        if not self.compiled or self.comm.size > 1 or self.spread or self.f0 is None:
            return None
        if not isinstance(self.port, DEMPort) or self.sim.between_steps():
            return None
        return self.c.compiled_step(self.emb)

    def _rank0_says(self, flag):
        """``bool(flag())`` as rank 0 reads it, on every rank (one broadcast on more ranks)."""
        if self.comm.size == 1:
            return bool(flag())
        return bool(self.comm.bcast(bool(flag()) if self.rank0 else None, root=0))

    def penalty_energy(self):
        """Energy in the penalty springs now (J; 0 for the multiplier tie)."""
        if not (self.bridging and self.tie == "penalty"):
            return 0.0
        gap = self.port.positions() - self.X_S - self.uS
        return 0.5 * self._dot(
            self.penalty * self._shell_mass / (self.n * self.dt) ** 2, np.sum(gap**2, axis=1)
        )

    def solve_static(self, tol=1e-6, force_tol=1e-4, max_cycles=500):
        """Quasi-static coupled equilibrium: cycles of ``step()`` until the shell displacement
        changes by less than ``tol`` times its size in one cycle and the largest unbalanced
        force on a free particle is below ``force_tol`` times the largest shell force.
        Returns the cycle count."""
        if self.dynamic:
            raise InputError(
                "Coupling.solve_static: the continuum is in dynamic mode; build it with "
                "mode='static'."
            )
        for k in range(1, max_cycles + 1):
            self.step()
            scale = max(self._largest(self.uS), 1e-300)
            ratio = self.unbalanced_ratio()
            if self.change <= tol * scale and ratio <= force_tol:
                return k
        raise RuntimeError(
            "Coupling.solve_static: shell displacement still changing by "
            f"{self.change / scale:.2e} "
            f"(relative), unbalanced-force ratio {ratio:.2e}, after {max_cycles} cycles; raise "
            "max_cycles or n_sub, or lower 'relaxation'."
        )

    def relax(self, tol=1e-8, every=50, max_steps=200_000):
        """Dynamic relaxation of a damped coupled system (dynamic continuum with ``damping``,
        DEM with viscous or local damping): continuum steps until, over ``every`` of them, no
        particle and no shell point moves by more than ``tol`` times the largest displacement
        so far. Returns the number of continuum steps."""
        if not self.dynamic:
            raise InputError(
                "Coupling.relax: needs a dynamic continuum; with mode='static' use solve_static()."
            )
        x_ref = self._scene(lambda: self.port.positions_by_id())
        x_prev, u_prev = x_ref, self.uS.copy()
        for k in range(1, int(max_steps) + 1):
            self.step()
            if k % every:
                continue
            x = self._scene(lambda: self.port.positions_by_id())
            scale = max(float(np.abs(x - x_ref).max()), self._largest(self.uS), 1e-300)
            change = max(float(np.abs(x - x_prev).max()), self._largest(self.uS - u_prev))
            if change <= tol * scale:
                return k
            x_prev, u_prev = x, self.uS.copy()
        raise RuntimeError(
            f"Coupling.relax: still moving by {change / scale:.2e} of the largest displacement per "
            f"{every} steps after {max_steps} steps; raise the damping or max_steps."
        )

    def multipliers(self):
        """Bridging: the last step's tie forces on the continuum at this rank's shell grains, N ((k,
        3))."""
        return self._lambda if self._lambda is not None else np.zeros((self.X_S.shape[0], 3))

    def unbalanced_ratio(self):
        """Largest force on a free particle over the largest shell force (collective)."""
        top = max(self._largest(self._f_last + self.f0), 1e-300)
        return self._scene(lambda: self.port.largest_free_force(), MPI.MAX) / top

    # ------------------------------------------------------------------ restart
    _STATE = ("cg_iterations", "steps", "time", "W_point", "_e_c0", "change", "balanced")
    # per shell grain, each rank its own
    _SHELL = ("X_S", "_shell_mass", "f0", "_f_kick", "_f_last", "_carry", "_lambda", "uS", "vS")
    # what moves with the shell grains: those and the values that span DEM steps within a step
    _CARRIED = _SHELL + ("_vb", "_gap", "_impulse", "_total", "_u_T")

    STATE_VERSION = 1  # the layout of ``state()``'s record (femdem.io.records)

    def state(self):
        """What a restart needs besides the DEM's Simulation (collective): the exchange's
        running values (the initial shell forces, the last forces and multipliers, the shell
        kinematics, the interface work) and the continuum's ``state()`` (on rank 0). Each
        rank's dict holds the values of the shell grains it holds (a DEM on rank 0: all on
        rank 0; spread: each rank its own, saved with its part of the DEM)."""
        st = {k: getattr(self, k) for k in self._STATE + self._SHELL}
        st = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in st.items()}
        st["shell_ids"] = self.port.ids.copy()
        st["shell_keys"] = self.port.keys.copy()
        st["continuum"] = self.c.state()
        return records.make("coupling", self.STATE_VERSION, st)

    def set_state(self, state, sim=None):
        """Put back ``state()`` on a coupling built as the saved one was (same scene, same
        initial DEM); ``sim``: the restored Simulation (rank 0; spread: each rank's part),
        which the port then drives instead of the one the coupling was built on. Collective;
        ``state`` is read on rank 0 (the others may pass None), spread on every rank (each
        its own)."""
        mine = self.spread or self.rank0  # this rank's state holds shell grains
        if mine:
            state = records.read(
                state,
                "coupling",
                self.STATE_VERSION,
                self._STATE + self._SHELL + ("shell_ids", "shell_keys", "continuum"),
                "Coupling.set_state",
            )
        cont = state["continuum"] if self.rank0 else None
        shared = self.comm.bcast(
            {k: v for k, v in state.items() if k in self._STATE} if self.rank0 else None, root=0
        )
        given = self.comm.bcast(
            {k: state[k] is not None for k in self._SHELL if k in state} if self.rank0 else None,
            root=0,
        )
        ids = np.asarray(state["shell_ids"], np.int64) if mine else np.zeros(0, np.int64)
        saved = self.comm.allreduce(int(ids.size))
        if saved != self.n_shell:
            raise InputError(
                f"Coupling.set_state: the state has {saved} shell grains, this coupling "
                f"{self.n_shell}; resume on the scene the run was started on."
            )
        if sim is not None and mine:
            self.port.detach()
            self.sim, self.port = sim, DEMPort(sim)
            self.port.carry(self, self._CARRIED)
            if isinstance(getattr(sim, "timers", None), Timer):
                self.timers = sim.timers
        self.port.attach_ids(ids, state.get("shell_keys") if mine else None)
        for k, v in shared.items():
            setattr(self, k, v)
        for k, has in given.items():
            v = (
                state[k]
                if mine
                else (np.zeros((0,) + ((3,) if k != "_shell_mass" else ())) if has else None)
            )
            setattr(self, k, v.copy() if isinstance(v, np.ndarray) else v)
        self._seen, self.port.moved = self._rebuilds(), False
        if self.spread:  # (the saved run's grains may sit on other ranks than the fresh scene's)
            self.emb = self.c.locate(self.X_S, pad=self._pad)
            self._pre = None
        self.c.set_state(cont)

    # ------------------------------------------------------------------ reporting
    def shell_forces(self):
        """The last shell forces handed over at this rank's shell grains (N, (k, 3)), relative
        to the first step's."""
        return self._f_last

    def energy_balance(self):
        """The ledger of the coupled system (J): DEM and continuum energies, their external
        works and dissipation, the work of the two sides on each other (``W_point``: shell
        forces on the continuum; ``W_shell``: the moving shell on the DEM) and
        ``created`` = change of total energy - external work + dissipation, which is ~0 when
        the interface neither makes nor destroys energy."""
        ec = self.c.energy()
        c_created = ec["kinetic"] + ec["strain"] - ec["work"] + ec["dissipated"] - self._e_c0
        d = self._scene(lambda: self.port.energy_balance())
        # the DEM books the driven shell's work on it as external ("work_driven") and the
        # continuum books W_point in its "work": both are interface work here. With
        # subtract_initial the first step's shell forces f0 act as a fixed external load (an
        # in-situ stress): their work -f0 . (x_S - X_S) is external.
        W_pre = (
            -self._dot(self.f0, self.port.positions() - self.X_S) if self.f0 is not None else 0.0
        )
        W_shell = d["work_driven"] - W_pre + d["work_constraint"]
        created = d["created"] + c_created + W_shell + self.W_point + self.penalty_energy()
        scale = (
            d["scale"]
            + abs(ec["work"] - self.W_point)
            + abs(ec["strain"])
            + abs(ec["kinetic"])
            + 1e-300
        )
        return {
            "dem_energy": d["energy"],
            "continuum_energy": ec["kinetic"] + ec["strain"],
            "W_point": self.W_point,
            "W_shell": W_shell,
            "interface_work": self.W_point + W_shell,
            "created": created,
            "scale": scale,
            "relative_error": created / scale,
        }

    def timing_report(self, wall=None, comm=None):
        """Wall time by phase (s and %; the DEM's phases too, on rank 0): ``Timer.report``;
        with ``comm`` the min / max over its ranks (collective then)."""
        return self.timers.report(wall=wall, comm=comm)


# ---------------------------------------------------------------------- the schemes
# The coupling's four schemes, each a strategy behind one step interface: ``step()`` takes one
# continuum step (n DEM steps) of its Coupling, through the coupling's DEM port and continuum
# (the equations are in this module's docstring): LayerExplicit (layer, dynamic continuum),
# LayerStatic (layer, quasi-static continuum: DEM cycles and solves), BridgingMultipliers
# (velocities tied by multipliers, CG) and BridgingPenalty (the shell held by penalty springs).
# A scheme keeps no state of its own: what spans steps is the coupling's (its per-shell values
# move with their grains when the DEM is spread), so a checkpoint of the coupling is one of its
# scheme. They live here, beside the Coupling whose books they keep.


class Scheme:
    """One continuum step of ``cp`` (a Coupling): ``step()``. ``fuses``: whether the run may
    take the DEM sub-steps after one step's exchange together with the next step's first."""

    name = ""
    fuses = False

    def __init__(self, cp):
        self.cp = cp

    def step(self):
        raise NotImplementedError


class LayerExplicit(Scheme):
    name = "layer, explicit continuum"
    fuses = True

    def step(self, first=None, ahead=False):
        """One layer step; ``first``: the shell forces of its first DEM step when the last call
        took it already; ``ahead``: take the next step's first DEM step with this one's last."""
        cp = self.cp
        n, dt = cp.n, cp.dt
        f = cp._dem_step() if first is None else first
        cp._follow()
        if cp.exchange == "sample" or cp._f_kick is None:
            kick = f
        else:
            kick = cp._f_kick  # the mean over the previous continuum step's DEM steps
        t0, r0 = time.perf_counter(), Route.seconds
        cp.c.clear_point_forces()
        cp.c.add_point_forces(cp.emb, kick)
        v_old = cp.vS
        cp.c.advance(n * dt)
        u_T = cp.uS
        cp.uS = cp.c.displacement_at(cp.emb)
        cp.vS = cp.c.velocity_at(cp.emb)
        cp._book_continuum(t0, r0)
        cp.W_point += cp._dot(kick, 0.5 * (v_old + cp.vS)) * n * dt
        # (what spans DEM steps is kept among the carried per-shell values: a spread DEM may
        # hand shell grains to other ranks at any step)
        cp._total = f.copy() if cp.exchange == "average" else None
        # the first DEM step moved the shell at the old velocity: put it on the new path
        cp._set_shell(cp.vS, cp.X_S + u_T + dt * cp.vS)
        if cp.exchange == "average":
            for _j in range(1, n):
                cp._total += cp._dem_step()
            cp._f_kick = cp._total / n
        elif n > 1 or ahead:
            # only the last sub-step's forces are read: the n - 1 steps (and the next step's
            # first) in one compiled call
            cp._dem_step(n - 1 + int(ahead))
        cp._total = None
        cp.steps += 1
        cp.time += n * dt

    def run_compiled(self, cs, total, until=None, ramp=None):
        """``total`` layer steps as ``step`` takes them, fused, in one compiled loop around the
        continuum's compiled step ``cs`` (a CompiledStep) that comes back here only for what the
        DEM's stepping hands to Python (and stops as ``Coupling.run`` does with ``until``),
        with a wall still short of its speed in ``ramp`` (a SpeedRamp, or None); returns the
        steps taken."""
        cp = self.cp
        state = np.zeros(fused.N_STATE, np.int64)
        state[fused.TOTAL], state[fused.STAGE], state[fused.LEFT] = total, fused.LEAD, 1
        state[fused.RAMPING] = ramp is not None
        ramp_row = ramp.row(cp.sim.walls) if ramp is not None else np.zeros(7)
        sums = np.zeros(fused.N_SUMS)
        sums[fused.W_POINT], sums[fused.TIME] = cp.W_point, cp.time
        cp._f_last = np.zeros_like(cp.X_S)
        cp.uS, cp.vS = cp.uS.copy(), cp.vS.copy()  # (changed in place below)
        stop = False

        def check():
            # stop at the end of the step in progress, or of the next if it runs ahead
            nonlocal stop
            if until is not None and not stop and bool(until()):
                stop = True
                state[fused.TOTAL] = min(state[fused.TOTAL], state[fused.TAKEN] + 2)

        check()
        try:
            self._loop(cs, state, sums, check, ramp_row)
        finally:  # (what was taken is booked, whatever stopped the loop)
            cs.finish()
            cp.W_point, cp.time = float(sums[fused.W_POINT]), float(sums[fused.TIME])
            cp.steps += int(state[fused.TAKEN])
        return int(state[fused.TAKEN])

    def _loop(self, cs, state, sums, check, ramp_row):
        """The compiled loop's calls, each followed by what the DEM does in Python after a
        call of its stepping, until ``state`` says the steps are taken."""
        cp = self.cp
        sim, port = cp.sim, cp.port
        while True:
            call = sim.compiled_call(1)
            fn = fused.layer_run_function(call.fn, cs.kernel)
            before = sums.copy()
            t0 = time.perf_counter()
            fn(
                state,
                sums,
                call.rechunk,
                call.args,
                cp.n,
                sim.dt,
                port.rows(),
                cp._shell_mass,
                sim.gravity,
                cp.f0,
                cp._f_last,
                cp.X_S,
                cp.uS,
                cp.vS,
                cs.args,
                cs.acc,
                ramp_row,
            )
            wall = time.perf_counter() - t0
            spent = sums - before
            per_cycle = wall / spent[fused.C_CALL] if spent[fused.C_CALL] > 0 else 0.0
            d_call = call.stats[ST.T_CALL] - call.stats_before[ST.T_CALL]
            cp.timers["continuum"] += spent[fused.C_CONTINUUM] * per_cycle
            cp.timers["exchange"] += spent[fused.C_EXCHANGE] * per_cycle
            # (a move's work not yet booked by a DEM step waits for the next call's first)
            unbooked = float(call.scal[ST.S_DRIVEN])
            sim.after_compiled_call(
                call, int(state[fused.DEM_STEPS]), int(state[fused.STATUS]), d_call * per_cycle
            )
            sim.add_driven_work(unbooked)
            if state[fused.STAGE] == fused.CONT and state[fused.TAKEN] >= state[fused.TOTAL]:
                return
            check()


class LayerStatic(Scheme):
    name = "layer, quasi-static continuum"

    def step(self):
        """n DEM steps with the shell moving linearly onto the last continuum solution, then a
        continuum solve for the shell forces of the last DEM step."""
        cp = self.cp
        n, dt = cp.n, cp.dt
        start = cp.port.positions() - cp.X_S
        cp._set_shell((cp.uS - start) / (n * dt))
        f = cp._dem_step(n)
        cp._follow()
        t0, r0 = time.perf_counter(), Route.seconds
        cp.c.clear_point_forces()
        cp.c.add_point_forces(cp.emb, f)
        cp.c.solve(**cp.solve_options)
        new = cp.c.displacement_at(cp.emb)
        cp._book_continuum(t0, r0)
        cp.change = cp._largest(new - cp.uS)
        cp.uS = cp.uS + cp.relaxation * (new - cp.uS)
        cp.steps += 1
        cp.time += n * dt


class Bridging(Scheme):
    """What the two bridging ties share: a DEM sub-step with the shell's velocities changed
    after it as a tie impulse."""

    def tied_substep(self, change):
        """One DEM step, then the shell's velocities changed by ``change(v_after_step)`` as a
        tie impulse (Simulation.constrain); returns that impulse (N s, (n_shell, 3))."""
        cp = self.cp
        port = cp.port
        cp._vb = port.velocities()
        port.step()
        cp._follow()
        dv = change(port.velocities())
        port.constrain(dv, cp._vb)
        cp._vb = None
        return cp._shell_mass[:, None] * dv


class BridgingMultipliers(Bridging):
    name = "bridging, multipliers"

    def step(self):
        cp = self.cp
        n, dt = cp.n, cp.dt
        Dt = n * dt
        cp._vb = cp.port.velocities()  # (carried: the step may hand shell grains to other ranks)
        cp.port.step()
        cp._follow()
        vb, vd = cp._vb, cp.port.velocities()
        cp._vb = None
        v_pred = vb + n * (vd - vb)  # the shell's trial velocity over the whole continuum step
        md = cp._shell_mass
        carry = cp._carry / Dt  # the force that pays back last step's impulse difference
        lam = {}

        def tie(vc):
            t1, r1 = time.perf_counter(), Route.seconds
            lam["L"] = self.cg(v_pred - vc, md, Dt, cp._lambda)
            lam["r"] = Route.seconds - r1  # (the mobility's routing: exchange)
            lam["t"] = time.perf_counter() - t1 - lam["r"]
            return lam["L"]

        t0, r0 = time.perf_counter(), Route.seconds
        cp.c.clear_point_forces()
        cp.c.add_point_forces(cp.emb, carry)
        v_old = cp.vS
        cp.c.advance(Dt, tie=(cp.emb, tie))
        cp.uS = cp.c.displacement_at(cp.emb)
        cp.vS = cp.c.velocity_at(cp.emb)
        cp._book_continuum(t0 + lam["t"], r0)
        cp.timers["multipliers"] += lam["t"]
        L = lam["L"]
        cp.W_point += cp._dot(L + carry, 0.5 * (v_old + cp.vS)) * Dt
        dv = cp.vS - vd
        cp.port.constrain(dv, vb)
        cp._impulse, cp._lambda = md[:, None] * dv, L
        for _j in range(1, n):
            cp._impulse += self.tied_substep(lambda v: cp.vS - v)
        # momentum: the continuum is owed what the DEM shell took beyond -Dt Lambda
        cp._carry = -cp._impulse - Dt * cp._lambda
        cp._impulse = None
        cp.steps += 1
        cp.time += Dt

    def cg(self, b, md, Dt, x0=None):
        """Solve (Dt / m_d + mobility over Dt) Lambda = b by conjugate gradients, Jacobi-
        preconditioned (the back-end's mobility diagonal where it has one), from x0 (the last
        step's multipliers: they change little from step to step); the same iterations on
        every rank, so the collective mobility calls match."""
        cp = self.cp
        A = lambda L: Dt * L / md[:, None] + cp.c.mobility(cp.emb, L, Dt)  # noqa: E731
        if cp._pre is None or cp._pre[0] != Dt:
            mob = cp.c.mobility_diagonal(cp.emb, Dt)
            diag = Dt / md[:, None] + (mob if mob is not None else 0.0)
            cp._pre = (Dt, 1.0 / diag)
        pre = cp._pre[1]
        dot = cp._dot
        stop = cp.cg_tol * float(np.sqrt(dot(b, b)))
        if stop == 0.0:
            return np.zeros_like(b)  # both sides already move together
        if x0 is not None and cp.comm.allreduce(bool(np.any(x0)), op=MPI.LOR):
            x = x0.copy()
            r = b - A(x)
            cp.cg_iterations += 1
            if float(np.sqrt(dot(r, r))) <= stop:
                return x
        else:
            x = np.zeros_like(b)
            r = b.copy()
        z = pre * r
        d = z.copy()
        rz = dot(r, z)
        most = 30 * cp.n_shell
        for _ in range(most):
            Ad = A(d)
            alpha = rz / dot(d, Ad)
            x += alpha * d
            r -= alpha * Ad
            cp.cg_iterations += 1
            if float(np.sqrt(dot(r, r))) <= stop:
                return x
            z = pre * r
            rz, rz_old = dot(r, z), rz
            d = z + (rz / rz_old) * d
        raise RuntimeError(
            f"Coupling: the multiplier solve did not converge in {most} CG iterations "
            f"(residual {np.sqrt(dot(r, r)):.3e} against {stop:.3e})."
        )


class BridgingPenalty(Bridging):
    name = "bridging, penalty"

    def step(self):
        cp = self.cp
        n, dt = cp.n, cp.dt
        Dt = n * dt
        k = cp.penalty * cp._shell_mass / Dt**2  # N/m per grain
        gap = cp.port.positions() - cp.X_S - cp.uS
        f = k[:, None] * gap  # on the continuum; -f on the grains
        cp._lambda = f
        carry = cp._carry / Dt
        t0, r0 = time.perf_counter(), Route.seconds
        cp.c.clear_point_forces()
        cp.c.add_point_forces(cp.emb, f + carry)
        v_old, u_T = cp.vS, cp.uS
        cp.c.advance(Dt)
        cp.uS = cp.c.displacement_at(cp.emb)
        cp.vS = cp.c.velocity_at(cp.emb)
        cp._book_continuum(t0, r0)
        cp.W_point += cp._dot(f + carry, 0.5 * (v_old + cp.vS)) * Dt
        cp._impulse, cp._u_T = np.zeros_like(gap), u_T
        for j in range(n):
            cp._gap = cp.port.positions() - cp.X_S - (cp._u_T + j * dt * cp.vS)
            cp._impulse += self.tied_substep(
                lambda v: (
                    -dt
                    * (cp.penalty * cp._shell_mass / Dt**2)[:, None]
                    * cp._gap
                    / cp._shell_mass[:, None]
                )
            )
        cp._carry = -cp._impulse - Dt * cp._lambda
        cp._impulse = cp._gap = cp._u_T = None
        cp.steps += 1
        cp.time += Dt


def scheme_for(cp):
    """The scheme of a coupling's handshake, continuum mode and tie."""
    if cp.bridging:
        return (BridgingPenalty if cp.tie == "penalty" else BridgingMultipliers)(cp)
    return (LayerExplicit if cp.dynamic else LayerStatic)(cp)
