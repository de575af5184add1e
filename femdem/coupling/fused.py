"""The layer handshake's continuum steps in one compiled call.

``Coupling.run`` with the layer handshake, a dynamic continuum and the sampled exchange takes
each continuum step as: the shell's contact forces at the step's first DEM step go to the
continuum, which advances n dt; the shell is put on the continuum's new path and the step's
other DEM steps run (with the next step's first). In Python each of those is a call, and on a
pile of a thousand grains the calls cost about as much as the continuum. Here the whole
sequence, continuum step after continuum step, runs in one compiled loop (``layer_run``) around
the DEM's own compiled stepping and the continuum's (``Continuum.compiled_step``). It comes
back to Python only where the DEM's ``run`` would: a list rebuild, a bond event, new wall
lists, an error, a threaded scene's new chunks, the end.

The numbers are those of the Python steps (``LayerExplicit.step``) to the bit: the same
operations in the same order, the sums over the shell taken as numpy takes them
(``pairwise_sum``). ``tests/coupling/test_fused.py`` holds the two paths side by side.
"""

import numpy as np
from numba import njit

from ..dem import stepper as ST
from ..dem.binding import bind, unbound
from ..dem.ramped import R_DIR, R_SPEED, R_WALL, ramp_speed
from ..dem.stepper import cycles

# the state a call leaves for the next (int64): continuum steps to take in all, taken,
# stage (LEAD: the first DEM step before the first continuum step; CONT: a continuum step
# is next; DEM: DEM steps of the current step are left), the DEM steps left in this stage,
# whether the shell's forces are still to be read after the stage's DEM steps, whether a
# wall is still being brought up to speed (a SpeedRamp), and the last call's DEM steps and
# status
TOTAL, TAKEN, STAGE, LEFT, READ, RAMPING, DEM_STEPS, STATUS, N_STATE = range(9)
LEAD, CONT, DEM = 0, 1, 2
# the running sums (float64): work of the shell forces on the continuum, the coupling's time,
# and the cycles spent in the continuum's step, in the shell's exchange and in the whole call
W_POINT, TIME, C_CONTINUUM, C_EXCHANGE, C_CALL, N_SUMS = range(6)
# where the DEM's stepping arguments (``Simulation.compiled_call``: the stepping template's
# parameters after nsteps) hold what the loop reads; the loop passes all of them on by index
DEM_ARGS = ST.ADVANCE_ARGS
_WV, _X, _V, _F, _F_EXT, _SCAL, _CLOCK = (
    DEM_ARGS.index(name) for name in ("wvel", "x", "v", "f", "fext", "scal", "clock")
)


@njit(cache=True)
def _block_sum(a, lo, n):
    # numpy's pairwise summation on a block of at most 128 terms, term for term
    if n < 8:
        res = 0.0
        for i in range(lo, lo + n):
            res += a[i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    while i < n - n % 8:
        r0 += a[lo + i]
        r1 += a[lo + i + 1]
        r2 += a[lo + i + 2]
        r3 += a[lo + i + 3]
        r4 += a[lo + i + 4]
        r5 += a[lo + i + 5]
        r6 += a[lo + i + 6]
        r7 += a[lo + i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@njit(cache=True)
def pairwise_sum(a):
    """The sum of a contiguous float64 array as ``np.sum`` gives it (to the bit)."""
    flat = a.ravel()
    # numpy halves a longer run (the first half a multiple of 8 terms) and adds the halves'
    # sums: the same tree walked with a stack (a recursive function breaks Numba's cache)
    lo_s = np.empty(64, np.int64)
    n_s = np.empty(64, np.int64)
    vals = np.empty(64)
    top, nv = 0, 0
    lo_s[0], n_s[0] = 0, flat.size
    top = 1
    while top > 0:
        top -= 1
        lo, n = lo_s[top], n_s[top]
        if n < 0:  # (both halves done: their sums are the last two values)
            nv -= 1
            vals[nv - 1] = vals[nv - 1] + vals[nv]
        elif n <= 128:
            vals[nv] = _block_sum(flat, lo, n)
            nv += 1
        else:
            n2 = n // 2
            n2 -= n2 % 8
            lo_s[top], n_s[top] = 0, -1
            lo_s[top + 1], n_s[top + 1] = lo + n2, n - n2
            lo_s[top + 2], n_s[top + 2] = lo, n2
            top += 3
    return vals[0] if nv else 0.0


@njit(cache=True)
def _shell_forces(f, f_ext, rows, mass, gravity, f0, out):
    # DEMPort.contact_forces less the initial forces, in its order of operations
    for s in range(rows.size):
        i = rows[s]
        for a in range(3):
            out[s, a] = ((f[i, a] - mass[s] * gravity[a]) - f_ext[i, a]) - f0[s, a]


def _layer_run(
    state,
    sums,
    limit,
    dem,
    n,
    dt,
    rows,
    mass,
    gravity,
    f0,
    f_last,
    X_S,
    uS,
    vS,
    cargs,
    cacc,
    ramp,
):
    """Layer continuum steps until ``state[TOTAL]`` are taken, from where ``state`` says (the
    stage and the DEM steps left in it), or until the DEM's stepping stops for Python (its
    status in ``state[STATUS]``) or ``limit`` DEM steps are taken (>= 0; -1: none). ``dem``:
    the DEM stepping's arguments after nsteps; ``f_last``, ``uS``, ``vS`` the shell's last
    forces, displacement and velocity, changed in place; ``cargs``, ``cacc``: the continuum's
    compiled step's (``CompiledStep``). While ``state[RAMPING]``, each continuum step starts
    with its own first DEM step (none is taken ahead), at the wall velocity that ``ramp``
    (a SpeedRamp's row) gives at its start: as the steps of separate calls would be."""
    x, v, f, f_ext, scal = dem[_X], dem[_V], dem[_F], dem[_F_EXT], dem[_SCAL]
    wv, clock = dem[_WV], dem[_CLOCK]
    ns = rows.size
    kick = np.empty((ns, 3))
    u_new = np.empty((ns, 3))
    v_new = np.empty((ns, 3))
    prod = np.empty((ns, 3))
    ndt = n * dt
    c_start = cycles()
    taken = 0
    status = ST.DONE
    while True:
        stage = state[STAGE]
        if stage == CONT:
            if state[TAKEN] >= state[TOTAL]:
                break
            c0 = cycles()
            kick[:] = f_last
            v_old = vS.copy()
            cstep(cargs, kick, ndt, u_new, v_new, cacc)
            c1 = cycles()
            # the shell forces' work on the continuum, at the step's mean shell velocity
            for s in range(ns):
                for a in range(3):
                    prod[s, a] = kick[s, a] * (0.5 * (v_old[s, a] + v_new[s, a]))
            sums[W_POINT] += pairwise_sum(prod) * n * dt
            # the first DEM step moved the shell at the old velocity: onto the new path, the
            # work of that move booked with the next DEM step
            for s in range(ns):
                i = rows[s]
                for a in range(3):
                    xa = (X_S[s, a] + uS[s, a]) + dt * v_new[s, a]
                    prod[s, a] = (f_last[s, a] + f0[s, a]) * (xa - x[i, a])
                    x[i, a] = xa
                    v[i, a] = v_new[s, a]
                    uS[s, a] = u_new[s, a]
                    vS[s, a] = v_new[s, a]
            scal[ST.S_DRIVEN] = 0.0 + -pairwise_sum(prod)
            ahead = 1 if state[TAKEN] + 1 < state[TOTAL] and state[RAMPING] == 0 else 0
            state[LEFT] = n - 1 + ahead
            state[READ] = 0
            state[STAGE] = DEM
            sums[C_CONTINUUM] += c1 - c0
            sums[C_EXCHANGE] += cycles() - c1
            continue
        m = state[LEFT]
        if m > 0:
            state[READ] = 1
            if limit >= 0:
                m = min(m, limit - taken)
                if m <= 0:
                    break
            done, status = adv(m, dem)
            taken += done
            state[LEFT] -= done
            # (the extras are booked with a call's first step: none are left for the next)
            scal[ST.S_DRIVEN] = 0.0
            scal[ST.S_LOCK] = 0.0
            if status != ST.DONE or state[LEFT] > 0:
                break
        if state[READ]:  # (after the stage's last DEM step, in this call or an earlier one)
            c0 = cycles()
            _shell_forces(f, f_ext, rows, mass, gravity, f0, f_last)
            state[READ] = 0
            sums[C_EXCHANGE] += cycles() - c0
        state[STAGE] = CONT
        if stage == DEM:
            state[TAKEN] += 1
            sums[TIME] += ndt
            if state[RAMPING] and state[TAKEN] < state[TOTAL]:
                # the next step at its own speed, from its own first DEM step
                speed = ramp_speed(ramp, clock[0])
                w = int(ramp[R_WALL])
                for a in range(3):
                    wv[w, a] = speed * ramp[R_DIR + a]
                state[RAMPING] = 1 if speed != ramp[R_SPEED] else 0
                state[LEFT], state[READ], state[STAGE] = 1, 0, LEAD
    state[DEM_STEPS] = taken
    state[STATUS] = status
    sums[C_CALL] += cycles() - c_start


adv = cstep = unbound


def layer_run_function(advance, step_kernel):
    """``_layer_run`` bound to a DEM stepping function and a continuum's compiled step
    (cached on disk, one per pair)."""
    return bind(_layer_run, "serial", adv=ST.advance_tuple_function(advance), cstep=step_kernel)
