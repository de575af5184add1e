"""A DEM scene spread over MPI ranks: ``DistributedSimulation(comm, particles, law, walls,
servos)``.

Each rank steps the grains of its slab (``slabs.Slabs``) with the ghosts from the slab above
(``slabs.Halo``) appended after them: the local arrays hold the owned grains first, then the
ghosts. A pair across a cut is computed once, by the lower rank, which hands the ghost's side
back to its owner before the owners integrate. Wall contacts, integration and the ledger's
per-grain sums run over owned grains only; the sums (wall reactions, energies, works,
dissipations) are added over the ranks every step, so walls, servos and the ledger move the
same on every rank. At a list rebuild the grains migrate to the ranks that own them now, with
their pair and wall histories (pairs keyed by grain ids), and the ghosts are renewed.
"""

import glob
import math
import time

import numpy as np
from mpi4py import MPI

from ..errors import InputError
from . import kernels as K
from . import stepper as ST
from .domain import SlabDomain
from .neighbours import build_list, cell_order, reverse_list
from .particles import Particles
from .servo import Servo
from .simulation import Simulation
from .slabs import Halo, Slabs, migrate, pair_keys
from .walls import N_REACT

# the pair histories' keys: ids below 2**31 pack into one int64
_SHIFT = np.int64(2**31)
# the prefix of a law state's per-grain fields among the migrating fields, and of the carriers'
_LAW = "law."
_CARRY = "carry."


def rank_file(path, rank, ranks):
    """The file of rank ``rank``'s part of a distributed checkpoint ``path`` saved on ``ranks``."""
    return f"{path}.rank{rank}of{ranks}"


def _particles(fields, ids):
    """A Particles holding ``fields`` (dict of per-grain arrays, names of Particles.FIELDS)."""
    p = Particles.__new__(Particles)
    for name in Particles.FIELDS:
        setattr(p, name, np.ascontiguousarray(ids if name == "ids" else fields[name]))
    return p


class DistributedSimulation(Simulation):
    """The scene of ``particles`` (on rank 0; the other ranks may pass None) over the ranks
    of ``comm``, in slabs along ``axis`` (None: the longest side of the grains' box), with a
    Simulation's walls, servos and options. ``rebalance_every``: list rebuilds between
    re-cutting the slabs to equal grain counts (0: never). Every call that steps or reports
    is collective. ``sim.p`` holds this rank's grains (the first ``n_own`` rows) and its ghosts;
    ``gathered(name)`` gives a per-grain array of the whole scene ordered by id."""

    _domain_kind = SlabDomain

    def __init__(
        self,
        comm,
        particles,
        law,
        walls=(),
        servos=(),
        axis=None,
        rebalance_every=10,
        _live=None,
        **options,
    ):
        self.comm = comm
        root = comm.rank == 0
        # refused on every rank together (a rank stopping alone would leave the others waiting)
        bad = comm.bcast(
            None
            if not root
            else "rank 0 must give the scene's Particles"
            if not isinstance(particles, Particles)
            else "grain ids must lie below 2**31"
            if particles.ids.max() >= 2**31
            else None,
            root=0,
        )
        if bad:
            raise InputError(f"DistributedSimulation: {bad}.")
        opt = {**Simulation.defaults(), **options}
        # what every rank must agree on before the set-up: the skin and the ghost width
        r_stats = comm.bcast(
            (
                float(2.0 * np.mean(particles.r)),
                float(particles.r.max()),
                int(particles.n),
                float(particles.length_scale.max()),
            )
            if root
            else None,
            root=0,
        )
        d_mean, r_max, self.n_total, scale_max = r_stats
        skin = float(opt["skin"]) if opt["skin"] is not None else 0.2 * d_mean
        self.ghost_width = 2.0 * r_max + float(law.interaction_range) * scale_max + skin
        self.rebalance_every = int(rebalance_every)
        if root:  # checked on the whole scene, before any rank could stop alone
            try:
                probe = Simulation.__new__(Simulation)
                probe.p, probe.walls = particles, list(walls)
                probe.check_walls(probe.walls, opt["initial_wall_overlap"])
                error = None
            except InputError as e:
                error = str(e)
        error = comm.bcast(error if root else None, root=0)
        if error:
            raise InputError(error)
        nw, nh = len(walls), law.n_history
        keys, vals, dest = np.zeros((0, 2), np.int64), np.zeros((0, nh + 1)), np.zeros(0, np.int64)
        if root:
            ids = particles.ids.astype(np.int64)
            fields = {name: getattr(particles, name) for name in Particles.FIELDS if name != "ids"}
            # a live scene's wall histories and law fields travel with its grains
            fields["whist"] = _live["whist"] if _live is not None else np.zeros((ids.size, nw, nh))
            if _live is not None:
                fields.update({_LAW + k: a for k, a in _live["law"].items()})
        # the other ranks start empty, with rank 0's layout
        layout = comm.bcast(
            {k: (a.shape[1:], a.dtype) for k, a in fields.items()} if root else None, root=0
        )
        if not root:
            ids, fields = (
                np.zeros(0, np.int64),
                {k: np.zeros((0,) + s, dt) for k, (s, dt) in layout.items()},
            )
        self.slabs = Slabs.balanced(comm, fields["x"], axis)
        if root and _live is not None:  # each pair's history to the rank that will compute it
            keys, vals = _live["pairs"]
            at = np.argsort(ids)
            xi, xj = (fields["x"][at[np.searchsorted(ids[at], keys[:, c])]] for c in (0, 1))
            dest = np.minimum(self.slabs.owner(xi), self.slabs.owner(xj))
        ids, fields, keys, vals = migrate(self.slabs, ids, fields, keys, vals, dest)
        self._pending = (keys, vals) if comm.bcast(_live is not None, root=0) else None
        self._compose(ids, fields)
        options = {**options, "skin": skin}
        whist = self.whist
        Simulation.__init__(self, self.p, law, walls, servos, **options)
        self.whist = whist  # (as composed: a live scene's, or zeros)
        if self._law_fields:
            self.law_state.take_grain_fields(self._law_fields)
        self._law_fields = None
        self._built = True

    def add_fix(self, fix):
        """As ``Simulation.add_fix``, for servos: a fix that sets values on grains (a
        ``DeadLoad``) goes on the Simulation before it is spread, where its grains are in
        one place (``spread`` carries it over)."""
        if not isinstance(fix, Servo):
            raise InputError(
                f"DistributedSimulation.add_fix: put the {getattr(fix, 'name', 'fix')} on the "
                "Simulation before spreading it (DistributedSimulation.spread carries it over)."
            )
        Simulation.add_fix(self, fix)

    def remove_fix(self, fix):
        if not isinstance(fix, Servo):
            raise InputError(
                f"DistributedSimulation.remove_fix: a {getattr(fix, 'name', 'fix')} is taken off "
                "the Simulation before it is spread; here only servos come and go."
            )
        Simulation.remove_fix(self, fix)

    @classmethod
    def spread(cls, comm, sim, axis=None, rebalance_every=10):
        """The live scene ``sim`` (a Simulation on rank 0; None elsewhere) spread over the
        ranks of ``comm`` with its whole state: grains, contact and bond histories (keyed by
        grain ids), wall histories, walls and servos as they are, the law's per-grain values
        and events, the step, the time and the ledger, so that it steps on as ``sim`` would.
        Collective."""
        root = comm.rank == 0
        live, what = None, None
        if root:
            keys, vals = cls._pair_histories(sim)
            live = {
                "pairs": (keys, vals),
                "whist": np.ascontiguousarray(sim.whist.transpose(1, 0, 2)),
                "law": {k: np.asarray(a) for k, a in sim.law_state.grain_fields().items()},
            }
            what = {
                "law": sim.law,
                "walls": sim.walls,
                "servos": sim.servos,
                "fixes": [f for f in sim.fixes if not isinstance(f, Servo)],
                "options": {
                    "gravity": sim.gravity,
                    "safety": sim.safety,
                    "local_damping": sim.alpha,
                    "viscous_damping": sim.visc,
                    "skin": sim.skin,
                    "reorder_every": sim.reorder_every,
                    "allow_unstable_dt": sim.allow_unstable,
                    "initial_wall_overlap": sim.wall_tol,
                    "blowup_factor": sim.blowup_factor,
                    "on_outgrown": sim.on_outgrown,
                    "step_bound": sim.step_bound,
                    "dt": "auto" if sim.auto_dt else sim.dt,
                },
                "ledger": sim.ledger_state(),
                "time": (sim.time, sim.steps),
                "counts": (sim.dt_changes, sim.unconverged_returns, sim.active_pairs, sim.outgrown),
            }
        what = comm.bcast(what, root=0)
        out = cls(
            comm,
            sim.p if root else None,
            what["law"],
            what["walls"],
            what["servos"],
            axis=axis,
            rebalance_every=rebalance_every,
            _live=live,
            **{**what["options"], "allow_unstable_dt": True, "initial_wall_overlap": 1e300},
        )
        # (the step and the walls were checked on one rank: a running scene may press a wall deeper)
        out.allow_unstable, out.wall_tol = (
            what["options"]["allow_unstable_dt"],
            what["options"]["initial_wall_overlap"],
        )
        out.take_ledger(what["ledger"])
        out.fixes += what["fixes"]  # (installed already: what they set, the grains carried over)
        out.time, out.steps = what["time"]
        out.dt_changes, out.unconverged_returns, out.active_pairs, out.outgrown = what["counts"]
        if root:
            # (rank 0 holds the scene's events so far)
            out.law_state.events = list(sim.law_state.events)
        return out

    # ------------------------------------------------------------------ the local arrays
    def _compose(self, ids, fields):
        """This rank's arrays from its owned grains (ids, fields, in the order to keep): cell
        order for locality, then the ghosts from the rank above appended."""
        order = cell_order(fields["x"], fields["r"], 0.0) if ids.size else np.zeros(0, np.int64)
        k = self.comm.rank
        if k < self.comm.size - 1 and order.size:
            # the grains that may pair with ghosts last: the pairs of the rows before them go on
            # while the ghosts' new positions are on their way
            near = fields["x"][order, self.slabs.axis] >= self.slabs.cuts[k + 1] - self.ghost_width
            order = np.concatenate([order[~near], order[near]])
        ids = ids[order]
        fields = {k: np.ascontiguousarray(a[order]) for k, a in fields.items()}
        self.halo = Halo(self.slabs, fields["x"], self.ghost_width)
        # the ghosts' fields in one message: every field as float64 columns (flags, counts and
        # ids below 2**53 are exact)
        names = [
            k for k in fields if k != "whist" and not k.startswith(_CARRY)
        ]  # (carriers keep owned rows only)
        sent = self.halo.sent
        cols = [
            np.asarray(fields[k][sent], np.float64).reshape(
                sent.size, int(np.prod(fields[k].shape[1:]))
            )
            for k in names
        ]
        widths = [c.shape[1] for c in cols]
        got = self.halo.down(np.hstack(cols + [ids[sent].astype(np.float64)[:, None]]))
        ghosts, at = {}, 0
        for k, w in zip(names, widths):
            ghosts[k] = (
                got[:, at : at + w].reshape((-1,) + fields[k].shape[1:]).astype(fields[k].dtype)
            )
            at += w
        ghost_ids = got[:, at].astype(np.int64)
        self.n_own = ids.size
        local = {k: np.concatenate([fields[k], ghosts[k]]) for k in ghosts}
        self.p = _particles(local, np.concatenate([ids, ghost_ids]))
        law_fields = {k[len(_LAW) :]: a for k, a in local.items() if k.startswith(_LAW)}
        if getattr(self, "law_state", None) is not None:
            self.law_state.take_grain_fields(law_fields)
        else:  # (a live scene's, composed before the law's state exists: taken after it does)
            self._law_fields = {k: a[: self.n_own] for k, a in law_fields.items()}
        carried = [
            {k.split(".", 2)[2]: a for k, a in fields.items() if k.startswith(f"{_CARRY}{c}.")}
            for c in range(len(getattr(self, "carriers", ())))
        ]
        if carried:
            self._carried_back(carried)
        wh = fields["whist"]
        whist = np.zeros((self.p.n,) + wh.shape[1:])
        whist[: self.n_own] = wh
        self.whist = np.ascontiguousarray(whist.transpose(1, 0, 2))
        self._ghost_sides = np.zeros((self.halo.n_ghosts, 7))

    def _owned_fields(self):
        n = self.n_own
        fields = {name: getattr(self.p, name)[:n] for name in Particles.FIELDS if name != "ids"}
        fields["whist"] = self.whist[:, :n].transpose(1, 0, 2)
        fields.update({_LAW + k: a for k, a in self.law_state.grain_fields().items()})
        for c, f in enumerate(self._carried_fields()):
            fields.update({f"{_CARRY}{c}.{k}": a for k, a in f.items()})
        return self.p.ids[:n].copy(), fields

    def _pair_histories(self, slabs=None):
        """The histories of the pairs this rank computes: keys (m, 2) of grain ids, smaller
        first, and rows (history as seen from the smaller id, then touch); with ``slabs``, also
        the rank that computes each after the grains move to their owners under them (a
        ghost sits where its owner has it, so both ranks judge it alike)."""
        i = np.repeat(np.arange(self.p.n), np.diff(self.row_start))
        j = self.nbr.astype(np.int64)
        keep = (self.touch != 0) | np.any(self.hist != 0.0, axis=1)
        i, j = i[keep], j[keep]
        h = self.hist[keep].copy()
        swap = self.p.ids[i] > self.p.ids[j]
        h[swap] *= self.flip
        keys, vals = pair_keys(self.p.ids, i, j), np.c_[h, self.touch[keep]]
        if slabs is None:
            return keys, vals
        return keys, vals, np.minimum(slabs.owner(self.p.x[i]), slabs.owner(self.p.x[j]))

    def _redistribute(self):
        """Grains to their owners now (their pair and wall histories with them), new ghosts."""
        ids, fields = self._owned_fields()
        if self.rebalance_every and self.rebuilds % self.rebalance_every == 0:
            self.slabs = Slabs.balanced(self.comm, fields["x"], self.slabs.axis)
        keys, vals, dest = self._pair_histories(self.slabs)
        ids, fields, keys, vals = migrate(self.slabs, ids, fields, keys, vals, dest)
        self._pending = (keys, vals)
        self._compose(ids, fields)
        n = self.p.n
        self._fw, self._tw, self._ncw = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n, np.int64)

    def rebuild_list(self, reorder=False):
        """The list over owned grains and ghosts (after the first: the grains migrate first)."""
        t0 = time.perf_counter()
        if getattr(self, "_built", False):
            self._redistribute()
        p, n = self.p, self.n_own
        self.cf = self.events = self.rev_start = self.rev_k = self.x_ref = None
        extra, halo, _ = self.pair_reach()
        row_start, nbr, _, _ = (
            build_list(p.x, p.r, extra, halo=halo)
            if p.n
            else (np.zeros(1, np.int64), np.zeros(0, np.int32), None, None)
        )
        # a ghost's row holds only pairs with other ghosts (ghosts come last): nobody's here
        m = int(row_start[n])
        row_start[n + 1 :] = m
        nbr = np.ascontiguousarray(nbr[:m])
        rev_k = np.empty(m, np.int32 if m < 2**31 else np.int64)
        rev_start, rev_k = reverse_list(row_start, nbr, p.n, rev_k)
        nh = self.law.n_history
        hist = np.zeros((m, nh))
        touch = np.zeros(m, np.uint8)
        if self._pending is not None and len(self._pending[0]) and m:
            keys, vals = self._pending
            have = keys[:, 0] * _SHIFT + keys[:, 1]
            i = np.repeat(np.arange(p.n), np.diff(row_start))
            new = pair_keys(p.ids, i, nbr)
            want = new[:, 0] * _SHIFT + new[:, 1]
            at = np.minimum(np.searchsorted(have, want), have.size - 1)
            hit = have[at] == want
            hist[hit] = vals[at[hit], :nh]
            touch[hit] = vals[at[hit], nh].astype(np.uint8)
            swap = hit & (p.ids[i] > p.ids[nbr])
            hist[swap] *= self.flip
        self._pending = None
        self.row_start, self.nbr, self.rev_start, self.rev_k = row_start, nbr, rev_start, rev_k
        self.hist, self.touch = hist, touch
        # rows before n_inner have no ghost among their pairs; the pair kernel takes them while
        # the ghosts' positions travel, then the rest (chunks of each part, outputs in one array)
        ghostly = np.flatnonzero(np.asarray(nbr) >= n)
        rows = np.searchsorted(row_start, ghostly, side="right") - 1
        self._n_inner = int(rows.min()) if rows.size else n
        a = K.pair_chunks(row_start[: self._n_inner + 1], touch, self.nchunks)
        b = K.pair_chunks(row_start[self._n_inner :], touch, self.nchunks) + self._n_inner
        self._pair_parts = (a, b)
        # (for the inherited _pair_kernel)
        self._chunks = np.stack([np.concatenate([a, b[1:]])] * 2)
        self._pair_out = np.zeros((2 * self.nchunks, K.N_OUT))
        self.cf = np.zeros((m, K.N_CF))
        self.events = np.zeros(m if self.law.pair_events else 0, np.uint8)
        self.x_ref = p.x.copy()
        self.inv_m = p.inv_mass()
        self.inv_i = p.inv_inertia()
        self._mr2 = self.comm.allreduce(float(np.sum(p.m[:n] * p.r[:n] ** 2)))
        self._wall_lists()
        self.rebuilds += 1
        self.timers["neighbours"] += time.perf_counter() - t0

    # ------------------------------------------------------------------ the scene over ranks
    def grains_moved(self):
        n, p = self.n_own, self.p
        moved = self.halo.forward(np.ascontiguousarray(np.c_[p.x[:n], p.v[:n], p.w[:n]]))
        p.x[n:], p.v[n:], p.w[n:] = moved[:, 0:3], moved[:, 3:6], moved[:, 6:9]

    def _spins_changed(self):
        n, p = self.n_own, self.p
        moved = self.halo.forward(np.c_[p.w[:n], p.flags[:n].astype(np.float64)])
        p.w[n:] = moved[:, 0:3]
        p.flags[n:] = moved[:, 3].astype(p.flags.dtype)
        self.inv_i[n:] = p.inv_inertia()[n:]

    # ------------------------------------------------------------------ the step
    def stable_dt(self):
        """The critical step (s) of the whole scene's network: the Gershgorin bound over the
        owned grains of every rank, each row completed with the pairs the rank below holds
        (``step_bound="eigen"``: the network's largest eigenvalue over the ranks instead)."""
        if self.step_bound == "eigen":
            lam = self.network_eigenvalue() * (1.0 + self.alpha)
            return 2.0 / math.sqrt(lam) if lam > 0 else math.inf
        g, v = self.wall_geometry()
        p, n, ps = self.p, self.n_own, self.law.pair_stiffness
        inv_m, inv_i = p.inv_mass(), p.inv_inertia()
        acc_t, acc_r = K.stiffness_pair_sums(
            ps,
            self.law.params,
            p.x,
            p.r,
            inv_m,
            inv_i,
            p.share,
            self.row_start,
            self.nbr,
            self.reach + self.skin,
        )
        back = self.halo.back(np.ascontiguousarray(np.c_[acc_t[n:], acc_r[n:]]))
        acc_t[self.halo.sent] += back[:, 0]
        acc_r[self.halo.sent] += back[:, 1]
        rows = K.stiffness_rows_from(
            ps,
            acc_t[:n],
            acc_r[:n],
            self.wparams,
            self.wkind,
            g,
            v,
            p.x[:n],
            p.r[:n],
            inv_m[:n],
            inv_i[:n],
            self.skin,
        )
        lam = float(rows.max()) if n else 0.0
        lam = self.comm.allreduce(lam, op=MPI.MAX) * (1.0 + self.alpha)
        return 2.0 / math.sqrt(lam) if lam > 0 else math.inf

    def _lone_contact_dt(self):
        return self.comm.allreduce(super()._lone_contact_dt(), op=MPI.MIN)

    def _advance(self, nsteps):
        """``nsteps`` steps (or up to a rebuild or an event), one at a time: the ranks hand
        ghost forces back and add up the step's sums between the kernels."""
        p, n, comm = self.p, self.n_own, self.comm
        if self.between_steps():
            raise InputError(
                "DistributedSimulation: a fix that needs Python after every step (a servo with a "
                "callable area) cannot run spread; give the servo a number or an Area of Lengths."
            )
        g, wv = self.wall_geometry()
        sv_i, sv_f = self._servo_arrays()
        scal = self._step_scalars()
        scal[ST.S_TRAVEL] = math.sqrt(K.max_travel2(p.x[:n], self.x_ref[:n]))
        kind = "threaded" if self.parallel else "serial_nrt_off"
        pk = self.law.pair_kernel(self.parallel)
        wk = K.wall_forces(self.law.pair_force, kind)
        ik = K.integrate(self._damped(), kind)
        nw = len(self.walls)
        base = nw * N_REACT
        own = [
            a[:n]
            for a in (
                p.x,
                p.v,
                p.w,
                p.f,
                p.t,
                p.r,
                p.m,
                self.inv_m,
                self.inv_i,
                p.flags,
                p.ncontact,
                p.f_ext,
            )
        ]
        x_o, v_o, w_o, f_o, t_o, r_o, m_o, im_o, ii_o, fl_o, nc_o, fe_o = own
        # (equal chunks: the walls over every row, as before, the integration over the owned ones)
        wall_chunks, own_chunks = K.equal_chunks(p.n, self.nchunks), K.equal_chunks(n, self.nchunks)
        sent = self.halo.sent
        pack = np.empty((sent.size, 9))
        io, po = self._int_out, self._pair_out
        ns = io.shape[1]
        npo = po.shape[1]
        # and two flags: a rank whose grains call for a rebuild, or went non-finite
        sums = np.zeros(ns + npo + 2)
        rebuild2 = scal[ST.S_REBUILD2]
        tm = {"pairs": 0.0, "exchange": 0.0, "walls": 0.0, "integrate": 0.0, "ledger": 0.0}
        status, done = ST.DONE, 0
        inner, outer = self._pair_parts
        nc = inner.size - 1
        po_inner, po_outer = po[:nc], po[nc:]
        moving = None  # the ghosts' new positions on their way (the last step's forward)
        for s in range(int(nsteps)):
            t0 = time.perf_counter()
            pk(
                self.law.params,
                p.x,
                p.v,
                p.w,
                p.r,
                self.inv_m,
                p.share,
                self.pair_scales(),
                self.row_start,
                self.nbr,
                self.hist,
                self.touch,
                self.cf,
                p.f,
                p.t,
                p.ncontact,
                self.events,
                self.kernel_reach(),
                self.dt,
                inner,
                po_inner,
            )
            ta = time.perf_counter()
            if moving is not None:
                K.unpack_rows(self.halo.down_finish(moving), n, p.x, p.v, p.w)
                moving = None
            tb = time.perf_counter()
            pk(
                self.law.params,
                p.x,
                p.v,
                p.w,
                p.r,
                self.inv_m,
                p.share,
                self.pair_scales(),
                self.row_start,
                self.nbr,
                self.hist,
                self.touch,
                self.cf,
                p.f,
                p.t,
                p.ncontact,
                self.events,
                self.kernel_reach(),
                self.dt,
                outer,
                po_outer,
            )
            t1 = time.perf_counter()
            K.gather_sides(
                n, p.n, self.rev_start, self.rev_k, self.touch, self.cf, self._ghost_sides
            )
            back = self.halo.back(self._ghost_sides)
            K.add_rows(sent, back, p.f, p.t, p.ncontact)
            t2 = time.perf_counter()
            wk(
                self.wparams,
                self.wkind,
                g,
                wv,
                self.whist,
                self._wall_start,
                self._wall_rows,
                p.x,
                p.v,
                p.w,
                p.r,
                self.inv_m,
                self._fw,
                self._tw,
                self._ncw,
                self.dt,
                wall_chunks,
                io,
            )
            t3 = time.perf_counter()
            ik(
                x_o,
                v_o,
                w_o,
                f_o,
                t_o,
                r_o,
                m_o,
                im_o,
                ii_o,
                fl_o,
                nc_o,
                fe_o,
                scal[ST.S_FEXT] != 0.0,
                self._fw,
                self._tw,
                self._ncw,
                self.rev_start,
                self.rev_k,
                self.touch,
                self.cf,
                self.gravity[0],
                self.gravity[1],
                self.gravity[2],
                self.dt,
                self.alpha,
                self.visc,
                base,
                own_chunks,
                io,
            )
            t4 = time.perf_counter()
            # the step's sums over every rank (reactions, energies, works, dissipations) and, in
            # the same call, whether any rank's grains need a new list: finish_step's own test
            # on this rank's travel bound (the largest speed stays this rank's: its bound covers
            # its own grains, a ghost's owner covers the ghost)
            speed2 = io[:, base + K.MAX_SPEED2].max()
            bound2 = (scal[ST.S_TRAVEL] + math.sqrt(speed2) * self.dt) ** 2
            if bound2 > rebuild2 and math.isfinite(bound2):
                bound2 = K.max_travel2(x_o, self.x_ref[:n])
            sums[:ns] = io.sum(axis=0)
            sums[ns : ns + npo] = po.sum(axis=0)
            sums[-2] = float(bound2 > rebuild2)
            sums[-1] = float(not math.isfinite(bound2))
            comm.Allreduce(MPI.IN_PLACE, sums, op=MPI.SUM)
            io[:] = 0.0
            po[:] = 0.0
            io[0] = sums[:ns]
            io[0, base + K.MAX_SPEED2] = speed2
            po[0] = sums[ns : ns + npo]
            t5 = time.perf_counter()
            c_walls, c_ledger = self._stats[ST.T_WALLS], self._stats[ST.T_LEDGER]
            status = ST.finish_step(
                self.wkind,
                g,
                wv,
                self._wref,
                self._react,
                sv_i,
                sv_f,
                self._L,
                scal,
                self._stats,
                io,
                po,
                nw,
                s,
                x_o,
                self.x_ref[:n],
            )
            t6 = time.perf_counter()
            # wall motion and servos, then the ledger, in the shares the cycle counter gives
            cw, cl = self._stats[ST.T_WALLS] - c_walls, self._stats[ST.T_LEDGER] - c_ledger
            share = cw / (cw + cl) if cw + cl > 0 else 0.0
            # a rebuild or a non-finite position on one rank is one for all
            if sums[-1] > 0:
                status = ST.NONFINITE
            elif sums[-2] > 0 and status in (ST.DONE, ST.WALLS):
                status = ST.REBUILD
            started = self.time
            self.time += self.dt
            done += 1
            # the ghosts follow their owners: sent now, waited for after the next step's inner pairs
            K.pack_rows(sent, x_o, v_o, w_o, pack)
            moving = self.halo.down_start(pack)
            t7 = time.perf_counter()
            tm["pairs"] += (ta - t0) + (t1 - tb)
            tm["exchange"] += (tb - ta) + (t2 - t1) + (t5 - t4) + (t7 - t6)
            tm["walls"] += t3 - t2 + share * (t6 - t5)
            tm["integrate"] += t4 - t3
            tm["ledger"] += (1.0 - share) * (t6 - t5)
            if status != ST.DONE:
                break
        if moving is not None:  # (the ghosts are where their owners are between calls)
            t0 = time.perf_counter()
            K.unpack_rows(self.halo.down_finish(moving), n, p.x, p.v, p.w)
            tm["exchange"] += time.perf_counter() - t0
        for name, v in tm.items():
            self.timers[name] += v
        self.steps += done
        self._driven_extra = 0.0
        self._lock_extra = 0.0
        self.active_pairs = int(self._stats[ST.T_ACTIVE])
        self.unconverged_returns = int(self._stats[ST.T_UNCONV])
        if done:
            # (the step's outputs are the scene's sums: every rank books)
            self._after_pair_events(started)
        self._end_call(status, g, wv, status == ST.REBUILD)
        return done

    # ------------------------------------------------------------------ checkpoints
    # the records of a Simulation and this rank's part of the spread: its slabs, halo and counts
    RESTART = {
        **Simulation.RESTART,
        # (its chunks are cut at its own list rebuilds only, with no count of steps since)
        "list": (1, tuple(a for a in Simulation.RESTART["list"][1] if a != "_chunked_at")),
        "domain": (
            1,
            (
                "comm",
                "slabs",
                "halo",
                "n_own",
                "n_total",
                "ghost_width",
                "rebalance_every",
                "_built",
                "_ghost_sides",
                "_law_fields",
                "_n_inner",
                "_pair_parts",
                "_pending",
            ),
        ),
    }

    def __getstate__(self):
        state = Simulation.__getstate__(self)
        # (a communicator does not pickle: ``resume`` hands in the new one)
        state["domain"]["comm"] = None
        return state

    def save(self, path):
        """Write this rank's part of the scene (its grains, ghosts, list with the contact
        histories, walls, fixes, ledger, slabs) to ``rank_file(path, rank, ranks)``, each rank
        its own file, atomically; ``resume(comm, path)`` continues it bit for bit on as many
        ranks. Collective. Returns the bytes written by this rank."""
        from ..io import checkpoint

        comm = self.comm
        nbytes, error = 0, None
        try:
            nbytes = checkpoint.save(
                rank_file(path, comm.rank, comm.size),
                {"distributed": self, "rank": comm.rank, "ranks": comm.size},
            )
        except (
            Exception
        ) as e:  # (on every rank together: one rank failing alone would leave the rest waiting)
            error = f"rank {comm.rank} could not write its part: {e}"
        errors = [
            e for e in comm.allgather(error) if e
        ]  # every part written before any rank goes on
        if errors:
            raise InputError(f"DistributedSimulation.save: {errors[0]}.")
        return nbytes

    @classmethod
    def resume(cls, comm, path):
        """The scene ``save(path)`` wrote, on the ranks of ``comm``, which must be as many as
        saved it (a missing or foreign part is refused on every rank by name). Collective."""
        from ..io import checkpoint

        error, sim = None, None
        try:
            state = checkpoint.load(rank_file(path, comm.rank, comm.size))
            sim = state.get("distributed") if isinstance(state, dict) else None
            if (
                not isinstance(sim, cls)
                or state.get("ranks") != comm.size
                or state.get("rank") != comm.rank
            ):
                error = (
                    f"{rank_file(path, comm.rank, comm.size)!r} is not this rank's part of a "
                    "distributed scene"
                )
        except Exception as e:  # (refused on every rank together)
            error = str(e)
        errors = [e for e in comm.allgather(error) if e]
        if errors:
            saved = sorted(glob.glob(glob.escape(path) + ".rank0of*"))
            hint = (
                (
                    f"; {saved[0]!r} was saved on {saved[0].rsplit('of', 1)[1]} ranks: resume with "
                    "that many (mpirun -n ...)"
                )
                if saved
                else ""
            )
            raise InputError(f"DistributedSimulation.resume: {errors[0]}{hint}.")
        return sim.attach(comm)

    def attach(self, comm):
        """This rank's part, unpickled, put on the ranks of ``comm`` (as many as saved it, this
        rank at the saved rank): a communicator does not pickle. Returns self."""
        self.comm = self.slabs.comm = self.halo.comm = comm
        return self

    # ------------------------------------------------------------------ the whole scene
    def gathered(self, name):
        """The per-grain array ``name`` (a Particles field) of the whole scene, ordered by id,
        on every rank. Collective; for output and checks, not for every step."""
        n = self.n_own
        ids = np.concatenate(self.comm.allgather(self.p.ids[:n]))
        vals = np.concatenate(self.comm.allgather(getattr(self.p, name)[:n]))
        return vals[np.argsort(ids)]

    def scene_particles(self):
        """The whole scene's grains as one Particles, ordered by id, on every rank (their
        fields as of the last step). Collective; for output, not for every step."""
        n = self.n_own
        parts = self.comm.allgather(
            (self.p.ids[:n], {f: getattr(self.p, f)[:n] for f in Particles.FIELDS if f != "ids"})
        )
        ids = np.concatenate([q[0] for q in parts])
        order = np.argsort(ids)
        fields = {f: np.concatenate([q[1][f] for q in parts])[order] for f in parts[0][1]}
        return _particles(fields, ids[order])

    def contact_forces(self):
        """Net contact force on every owned grain now (N, (n_own, 3)) without stepping: the
        pair forces at a zero step, the sides of pairs held on the rank below handed back.
        Collective."""
        f = Simulation.contact_forces(self)
        n = self.n_own
        out = f[:n].copy()
        out[self.halo.sent] += self.halo.back(np.ascontiguousarray(f[n:]))
        return out

    def timing_report(self, wall=None):
        return self.timers.report(
            wall=wall, steps=self.steps - self._timed_from, particles=self.n_total, comm=self.comm
        )
