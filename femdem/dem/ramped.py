"""A wall brought up to speed (``walls.SpeedRamp``) inside the DEM's compiled stepping.

While a wall ramps, each DEM step must start at the speed the ramp gives at its own start
time. Set from Python, that is one call of the compiled stepping per DEM step, and on a pile
of a thousand grains the calls cost more than the steps. Here the steps run one by one inside
one compiled loop (``_ramped_run``), each with the wall's velocity set as ``SpeedRamp.apply``
sets it, so the numbers are those of one call a step to the bit
(``tests/dem/test_ramped.py``). The coupling's compiled loop (``coupling.fused``) sets its
ramp's speeds with the same ``ramp_speed``.
"""

from numba import njit

from . import stepper as ST
from .binding import bind, unbound

_WV, _SCAL, _CLOCK = (ST.ADVANCE_ARGS.index(name) for name in ("wvel", "scal", "clock"))
# a ramp's row (walls.SpeedRamp.row): wall, direction (3), speed, t0, duration
R_WALL, R_DIR, R_SPEED, R_T0, R_DURATION = 0, 1, 4, 5, 6
# what a call leaves (int64): steps taken, the stepping's last status
TAKEN, STATUS, N_OUT = range(3)


@njit(cache=True)
def ramp_speed(ramp, t):
    """walls.SpeedRamp.speed_at for a ramp's row, term for term (m/s at time t, s)."""
    speed, duration = ramp[R_SPEED], ramp[R_DURATION]
    elapsed = t - ramp[R_T0]
    v = speed * min(1.0, elapsed / duration) if duration > 0 else speed
    return max(v, 0.01 * speed) if elapsed == 0 else v


def _ramped_run(limit, dem, ramp, out):
    """DEM steps while the wall of ``ramp`` (a SpeedRamp's row) is short of its speed, each
    at the velocity the ramp gives at its start, until ``limit`` steps are taken, the
    stepping stops for Python, or the next step would start at full speed (its velocity is
    then set and the step left to the caller). ``dem``: the stepping's arguments after
    nsteps. Fills ``out`` (TAKEN, STATUS)."""
    wv, scal, clock = dem[_WV], dem[_SCAL], dem[_CLOCK]
    w = int(ramp[R_WALL])
    taken = 0
    status = ST.DONE
    while taken < limit:
        speed = ramp_speed(ramp, clock[0])
        for a in range(3):
            wv[w, a] = speed * ramp[R_DIR + a]
        if speed == ramp[R_SPEED]:
            break
        done, status = adv(1, dem)
        taken += done
        # (the extras are booked with a call's first step: none are left for the next)
        scal[ST.S_DRIVEN] = 0.0
        scal[ST.S_LOCK] = 0.0
        if status != ST.DONE:
            break
    out[TAKEN], out[STATUS] = taken, status


adv = unbound


def ramped_run_function(advance):
    """``_ramped_run`` bound to a DEM stepping function (cached on disk, one per function)."""
    return bind(_ramped_run, "serial", adv=ST.advance_tuple_function(advance))
