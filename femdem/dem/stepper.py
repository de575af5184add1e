"""Many DEM steps per call in compiled code: pair forces, integration with walls, wall
motion, servos, the energy ledger and the checks that end a run early (a list rebuild, a
bond that broke, non-finite positions, an energy blow-up, a cylinder that closed).

One call advances up to ``nsteps`` steps and returns (steps done, status); Python then does
what only it can (rebuild the list or the walls' lists, hand pair events to the law, raise an error,
call back) and calls again. The kernels come in a threaded and a serial variant over the same
chunks, so both give the same numbers; small scenes use the serial one (``Simulation`` picks).
"""

import inspect
import math

import numpy as np
from llvmlite import ir
from numba import njit
from numba.core import cgutils, types
from numba.extending import intrinsic

from . import kernels as K
from .binding import bind, unbound
from .walls import CYLINDER, N_REACT, PREV

# what ended a call
DONE, REBUILD, EVENTS, NONFINITE, BLOWUP, CLOSED, WALLS = range(7)

# the ledger array: running sums of the per-step increments (works and dissipations, in
# the order of INC), the first and the last step's increments (the trapezoid rule), the
# energies now, E0, the energy scale and the number of steps booked (0: not started)
INC = (
    "work_gravity",
    "work_walls",
    "work_driven",
    "work_external",
    "work_constraint",
    "work_bond_handover",
    "dissipated_damping",
    "dissipated_contact_normal",
    "dissipated_contact_tangential",
    "dissipated_bond",
)
NOW = ("kinetic_translation", "kinetic_rotation", "strain")
N_INC = len(INC)
ACC, FIRST, LAST = 0, N_INC, 2 * N_INC
L_NOW = 3 * N_INC
L_E0, L_SCALE, L_COUNT = L_NOW + 3, L_NOW + 4, L_NOW + 5
N_LEDGER = L_NOW + 6
# increments that count towards the energy scale (works put in from outside)
_SCALED = (0, 1, 2, 3, 5)

# scalars handed in: dt, local damping, viscous damping, reach, rebuild distance^2,
# blow-up factor, roundoff energy floor, driven work and lock energy to book with the first
# step, the wall travel that calls for new wall lists, 1 if any applied force is set (else 0),
# and a bound on the particles' largest travel since the list was built (m; set by ``advance``)
(
    S_DT,
    S_ALPHA,
    S_VISC,
    S_REACH,
    S_REBUILD2,
    S_BLOWUP,
    S_NOISE,
    S_DRIVEN,
    S_LOCK,
    S_WALL_TRAVEL,
    S_FEXT,
    S_TRAVEL,
    N_SCAL,
) = range(13)
# stats: steps, unconverged return mappings, active pairs at the last step, and cycles spent in
# pairs, integrate, walls (contacts, motion and servos), ledger, the whole call
T_STEPS, T_UNCONV, T_ACTIVE, T_PAIRS, T_INTEGRATE, T_WALLS, T_LEDGER, T_CALL, N_STATS = range(9)
# servo arrays: wall, then two lengths (wall a, slot i, wall b, slot j; b < 0: zero; a < 0:
# the length is 1) whose product times the scale is the area; target, relax, vmax, scale,
# and the two lengths' offsets (m)
N_SERVO_I, N_SERVO_F = 9, 6


@intrinsic
def cycles(typingctx):
    """The processor's cycle counter (for phase timers: a few cycles to read)."""

    def codegen(context, builder, sig, args):
        fn = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(ir.IntType(64), []), "llvm.readcyclecounter"
        )
        return builder.call(fn, [])

    return types.int64(), codegen


@njit(cache=True)
def _length(g, a, i, b, j, offset):
    if a < 0:
        return 1.0
    return g[a, i] - (g[b, j] if b >= 0 else 0.0) + offset


@njit(cache=True)
def balance(L):
    """(created, scale) of the ledger array L: created = energy now - E0 - works + dissipated,
    works and dissipations by the trapezoid rule over the steps (J)."""
    t = np.empty(N_INC)
    for q in range(N_INC):
        t[q] = L[ACC + q] - 0.5 * (L[FIRST + q] + L[LAST + q])
    work = t[0] + t[1] + t[2] + t[3] + t[4] + L[ACC + 5]
    diss = t[6] + t[7] + t[8] + t[9]
    energy = L[L_NOW] + L[L_NOW + 1] + L[L_NOW + 2]
    created = energy - L[L_E0] - work + diss
    scale = abs(L[L_E0]) + L[L_SCALE] + abs(diss) + 1e-300
    return created, scale


@njit(cache=True)
def finish_step(
    wkind,
    wgeom,
    wvel,
    wref,
    react,
    sv_i,
    sv_f,
    L,
    scal,
    stats,
    int_out,
    pair_out,
    nw,
    booked,
    x,
    x_ref,
):
    """After the kernels of one step: wall reactions, wall motion, servos, the ledger and the
    end-of-step checks. ``pair_out`` has every output slot (a law leaves those it does not
    declare at zero); the extras in ``scal`` are booked when ``booked`` is 0 (the call's first
    step). The list's rebuild: no particle has moved further than the bound ``scal[S_TRAVEL]``
    plus the step's largest speed times dt; only when that exceeds half the skin are the
    positions compared with their references (``x_ref``), and the bound becomes the true
    travel. Returns the status (DONE to go on)."""
    dt = scal[S_DT]
    t0 = cycles()
    nc, ns = int_out.shape[0], int_out.shape[1]
    sums = np.zeros(ns)
    for c in range(nc):
        for s in range(ns):
            sums[s] += int_out[c, s]
    pair = np.zeros(pair_out.shape[1])
    for c in range(pair_out.shape[0]):
        for s in range(pair_out.shape[1]):
            pair[s] += pair_out[c, s]
    status = DONE
    wall_fix = 0.0
    for wi in range(nw):
        for s in range(N_REACT):
            react[wi, s] = sums[wi * N_REACT + s]
        for a in range(3):
            wgeom[wi, a] += wvel[wi, a] * dt
        travel = 0.0
        for a in range(3):
            travel += (wgeom[wi, a] - wref[wi, a]) ** 2
        travel = math.sqrt(travel)
        # the wall moves over this step at its current velocity, from this step's force to
        # the next one's: its work is that velocity times the mean of the two, so a velocity
        # changed since the last step (a servo, or by hand) is booked against this step's
        # force at the mean of the two velocities (the contact kernel booked the current one)
        dw = 0.0
        for a in range(3):
            dw += react[wi, a] * (wgeom[wi, PREV + a] - wvel[wi, a])
            wgeom[wi, PREV + a] = wvel[wi, a]
        if wkind[wi] == CYLINDER:  # the radial part: the normal forces along +-radial
            side = 1.0 if wgeom[wi, 9] > 0.0 else -1.0
            dw += side * react[wi, 6] * (wgeom[wi, PREV + 3] - wgeom[wi, 10])
            wgeom[wi, PREV + 3] = wgeom[wi, 10]
        wall_fix -= 0.5 * dt * dw
        if wkind[wi] == CYLINDER:
            wgeom[wi, 6] += wgeom[wi, 10] * dt
            travel += abs(wgeom[wi, 6] - wref[wi, 6])
            if wgeom[wi, 6] <= 0.0:
                status = CLOSED
        if travel > scal[S_WALL_TRAVEL] and status == DONE:
            status = WALLS
    for q in range(sv_i.shape[0]):
        wi = sv_i[q, 0]
        area = (
            sv_f[q, 3]
            * _length(wgeom, sv_i[q, 1], sv_i[q, 2], sv_i[q, 3], sv_i[q, 4], sv_f[q, 4])
            * _length(wgeom, sv_i[q, 5], sv_i[q, 6], sv_i[q, 7], sv_i[q, 8], sv_f[q, 5])
        )
        target, relax, vmax = sv_f[q, 0], sv_f[q, 1], sv_f[q, 2]
        err = target - react[wi, 6] / area
        k = react[wi, 7]
        if k > 0:
            speed = relax * area * err / (k * dt)
        else:  # not touching yet: approach at the speed limit (or not at all if unbounded)
            speed = vmax if math.isfinite(vmax) else 0.0
            speed = speed if err > 0 else -speed
        speed = min(max(speed, -vmax), vmax)
        if wkind[wi] == CYLINDER:  # positive speed moves the wall towards the particles
            wgeom[wi, 10] = -speed if wgeom[wi, 9] > 0 else speed
        else:
            for a in range(3):
                wvel[wi, a] = speed * wgeom[wi, 3 + a]
    t1 = cycles()
    base = nw * N_REACT
    e = sums[base:]
    inc = np.empty(N_INC)
    inc[0] = e[K.W_GRAV]
    inc[1] = e[K.W_WALL] + wall_fix
    inc[2] = e[K.W_DRIVEN] + (scal[S_DRIVEN] if booked == 0 else 0.0)
    inc[3] = e[K.W_EXT]
    inc[4] = 0.0
    inc[5] = pair[K.O_HANDOVER]
    inc[6] = e[K.D_DAMP]
    inc[7] = pair[K.O_DN] + e[K.D_WALL_N]
    inc[8] = pair[K.O_DT] + e[K.D_WALL_T]
    inc[9] = pair[K.O_BOND_DISS] + (scal[S_LOCK] if booked == 0 else 0.0)
    if L[L_COUNT] == 0:
        L[L_E0] = e[K.E_KIN_T] + e[K.E_KIN_R] + pair[K.O_STRAIN] + e[K.E_WALL]
        for q in range(N_INC):
            L[FIRST + q] = inc[q]
            L[ACC + q] = 0.0
        L[L_SCALE] = 0.0
    for q in range(N_INC):
        L[ACC + q] += inc[q]
        L[LAST + q] = inc[q]
    for q in _SCALED:
        L[L_SCALE] += abs(inc[q])
    L[L_NOW] = e[K.E_KIN_T]
    L[L_NOW + 1] = e[K.E_KIN_R]
    L[L_NOW + 2] = pair[K.O_STRAIN] + e[K.E_WALL]
    L[L_COUNT] += 1
    stats[T_STEPS] += 1
    stats[T_UNCONV] += pair[K.O_UNCONVERGED]
    stats[T_ACTIVE] = pair[K.O_ACTIVE]
    created, scale = balance(L)
    maxv2 = 0.0  # the largest over the chunks
    for c in range(nc):
        maxv2 = K.larger(maxv2, int_out[c, base + K.MAX_SPEED2])
    scal[S_TRAVEL] += math.sqrt(maxv2) * dt
    maxd2 = scal[S_TRAVEL] ** 2
    if maxd2 > scal[S_REBUILD2] and math.isfinite(maxd2):
        maxd2 = K.max_travel2(x, x_ref)
        scal[S_TRAVEL] = math.sqrt(maxd2)
    if pair[K.O_EVENTS] > 0 and status == DONE:
        status = EVENTS
    if not math.isfinite(maxd2):
        status = NONFINITE
    elif (
        L[L_COUNT] > 2 and created > scal[S_BLOWUP] * scale + scal[S_NOISE] and status != NONFINITE
    ):
        status = BLOWUP
    elif (status == DONE or status == WALLS) and maxd2 > scal[S_REBUILD2]:
        status = REBUILD  # (new wall lists come with it)
    t2 = cycles()
    stats[T_WALLS] += t1 - t0
    stats[T_LEDGER] += t2 - t1
    return status


# the names ``advance_function`` binds in ``_advance``: the law's pair kernel, the wall-contact
# kernel around its pair force and the integration kernel
pk = wk = ik = unbound


def advance_function(law, parallel, damped=True):
    """The compiled stepping loop around a law's pair kernel (``law.pair_kernel(parallel)``:
    the contract's signature, see ``femdem.dem.laws``), with the wall and integration kernels
    threaded or serial, the integration with or without damping (``kernels.integrate``);
    cached on disk, one per law, kind and damping (``binding``)."""
    kind = "threaded" if parallel else "serial_nrt_off"
    return bind(
        _advance,
        "serial",
        pk=law.pair_kernel(parallel),
        wk=K.wall_forces(law.pair_force, kind),
        ik=K.integrate(damped, kind),
    )


def _advance(
    nsteps,
    params,
    wparams,
    wkind,
    wgeom,
    wvel,
    wref,
    whist,
    wall_start,
    wall_rows,
    react,
    x,
    v,
    w,
    f,
    t,
    r,
    m,
    inv_m,
    inv_i,
    flags,
    x_ref,
    ncontact,
    fext,
    share,
    length_scale,
    fw,
    tw,
    ncw,
    row_start,
    nbr,
    rev_start,
    rev_k,
    hist,
    touch,
    cf,
    events,
    grav,
    scal,
    sv_i,
    sv_f,
    L,
    clock,
    stats,
    chunks,
    pair_out,
    int_out,
):
    """Up to ``nsteps`` steps; returns (steps done, status). ``clock`` = [time, time at
    the start of the last step] (s). ``chunks``: the pair kernel's bounds and the wall and
    integration kernels' (``kernels.step_chunks``)."""
    pair_bounds = chunks[0]
    bounds = chunks[1]
    c_start = cycles()
    scal[S_TRAVEL] = math.sqrt(K.max_travel2(x, x_ref))
    nw = wkind.shape[0]
    dt = scal[S_DT]
    status = DONE
    done = 0
    for s in range(nsteps):
        c0 = cycles()
        pk(
            params,
            x,
            v,
            w,
            r,
            inv_m,
            share,
            length_scale,
            row_start,
            nbr,
            hist,
            touch,
            cf,
            f,
            t,
            ncontact,
            events,
            scal[S_REACH],
            dt,
            pair_bounds,
            pair_out,
        )
        c1 = cycles()
        wk(
            wparams,
            wkind,
            wgeom,
            wvel,
            whist,
            wall_start,
            wall_rows,
            x,
            v,
            w,
            r,
            inv_m,
            fw,
            tw,
            ncw,
            dt,
            bounds,
            int_out,
        )
        c2 = cycles()
        ik(
            x,
            v,
            w,
            f,
            t,
            r,
            m,
            inv_m,
            inv_i,
            flags,
            ncontact,
            fext,
            scal[S_FEXT] != 0.0,
            fw,
            tw,
            ncw,
            rev_start,
            rev_k,
            touch,
            cf,
            grav[0],
            grav[1],
            grav[2],
            dt,
            scal[S_ALPHA],
            scal[S_VISC],
            nw * N_REACT,
            bounds,
            int_out,
        )
        c3 = cycles()
        stats[T_PAIRS] += c1 - c0
        stats[T_WALLS] += c2 - c1
        stats[T_INTEGRATE] += c3 - c2
        status = finish_step(
            wkind,
            wgeom,
            wvel,
            wref,
            react,
            sv_i,
            sv_f,
            L,
            scal,
            stats,
            int_out,
            pair_out,
            nw,
            s,
            x,
            x_ref,
        )
        clock[1] = clock[0]
        clock[0] += dt
        done += 1
        if status != DONE:
            break
    stats[T_CALL] += cycles() - c_start
    return done, status


# the stepping's arguments after nsteps, by name, in their order (what a caller that calls it
# from its own compiled loop indexes: femdem.coupling.fused)
ADVANCE_ARGS = tuple(inspect.signature(_advance).parameters)[1:]


def _advance_tuple(nsteps, dem):
    """The stepping ``adv`` with its arguments after nsteps in one tuple ``dem`` (the one
    place that spells out their count)."""
    return adv(
        nsteps,
        dem[0],
        dem[1],
        dem[2],
        dem[3],
        dem[4],
        dem[5],
        dem[6],
        dem[7],
        dem[8],
        dem[9],
        dem[10],
        dem[11],
        dem[12],
        dem[13],
        dem[14],
        dem[15],
        dem[16],
        dem[17],
        dem[18],
        dem[19],
        dem[20],
        dem[21],
        dem[22],
        dem[23],
        dem[24],
        dem[25],
        dem[26],
        dem[27],
        dem[28],
        dem[29],
        dem[30],
        dem[31],
        dem[32],
        dem[33],
        dem[34],
        dem[35],
        dem[36],
        dem[37],
        dem[38],
        dem[39],
        dem[40],
        dem[41],
        dem[42],
        dem[43],
        dem[44],
        dem[45],
    )


if len(ADVANCE_ARGS) != 46:
    raise ImportError(
        f"stepper: _advance_tuple passes the stepping's 46 arguments by index; it now has "
        f"{len(ADVANCE_ARGS)}: update its call of adv"
    )
adv = unbound


def advance_tuple_function(advance):
    """``_advance_tuple`` bound to a stepping function (``advance_function``), for the
    compiled loops that call the stepping from their own (femdem.coupling.fused,
    femdem.dem.ramped)."""
    return bind(_advance_tuple, "serial", adv=advance)
