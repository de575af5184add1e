"""Hertz-Mindlin contact with restitution damping (the verification law).

Normal: fn = max(K delta^(3/2) - alpha sqrt(m* K) delta^(1/4) vn, 0), K = 4/3 E* sqrt(R*)
(vn > 0 when separating; the contact never pulls).
With this damping (Tsuji's form) the restitution of a pair depends on alpha only, not on
the impact speed, so alpha is found from the requested e by solving the dimensionless
collision X'' = -max(X^(3/2) + alpha X^(1/4) X', 0) once (RK4 + bisection): the mapping is exact
to the solver's tolerance, not a fitted formula.
Tangential: incremental Mindlin no-slip spring kt = 8 G* sqrt(R* delta) with a Coulomb cap.
E* = [(1-nu1^2)/E1 + (1-nu2^2)/E2]^-1, G* = [(2-nu1)/G1 + (2-nu2)/G2]^-1; a wall is rigid
unless its material gives E and nu.
"""

import functools
import math

import numpy as np
from numba import njit

from ...errors import check_known, in_range, positive
from .base import ContactLaw, tangential_spring

_ESTAR, _GSTAR, _MU, _ALPHA, _DREF = range(5)


@njit(cache=True, inline="always")
def _collision_rhs(x, u, alpha):
    xp = max(x, 0.0)
    # the contact pushes, never pulls: the damped force is clamped at zero
    return u, -max(xp * math.sqrt(xp) + alpha * math.sqrt(math.sqrt(xp)) * u, 0.0)


@njit(cache=True)
def _restitution_of_alpha(alpha):
    """Rebound speed of X'' = -max(X^1.5 + alpha X^0.25 X', 0), X(0) = 0, X'(0) = 1 (RK4)."""
    h = 2.0e-4
    x = 0.0
    u = 1.0
    for _ in range(1_000_000):  # up to tau = 200, some 60 contact durations
        k1x, k1u = _collision_rhs(x, u, alpha)
        k2x, k2u = _collision_rhs(x + 0.5 * h * k1x, u + 0.5 * h * k1u, alpha)
        k3x, k3u = _collision_rhs(x + 0.5 * h * k2x, u + 0.5 * h * k2u, alpha)
        k4x, k4u = _collision_rhs(x + h * k3x, u + h * k3u, alpha)
        xn = x + h / 6.0 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x)
        un = u + h / 6.0 * (k1u + 2.0 * k2u + 2.0 * k3u + k4u)
        if xn <= 0.0 and x > 0.0:
            s = x / (x - xn)  # exit speed interpolated at the zero crossing
            return -(u + s * (un - u))
        x, u = xn, un
    return max(-u, 0.0)  # overdamped: still creeping out, no real rebound


@functools.lru_cache(maxsize=64)
def alpha_from_restitution(e):
    """Damping coefficient alpha giving restitution e for Hertz contacts with Tsuji damping."""
    if e >= 1.0:
        return 0.0
    # e(alpha) falls to ~0 near alpha = 3 (no rebound: the sphere creeps out for ever) and
    # creeps back up beyond it, so search the falling branch only, with e = 0 read as 1e-6.
    target = max(e, 1e-6)
    lo, hi = 0.0, 1.0
    while _restitution_of_alpha(hi) > target:
        hi *= 2.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if _restitution_of_alpha(mid) > target:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def _estar(E1, nu1, E2, nu2):
    inv = (1 - nu1**2) / E1 + (0.0 if math.isinf(E2) else (1 - nu2**2) / E2)
    return 1.0 / inv


def _gstar(E1, nu1, E2, nu2):
    G1 = E1 / (2 * (1 + nu1))
    inv = (2 - nu1) / G1
    if not math.isinf(E2):
        G2 = E2 / (2 * (1 + nu2))
        inv += (2 - nu2) / G2
    return 1.0 / inv


class HertzMindlinLaw(ContactLaw):
    """Hertz-Mindlin law for particles of Young's modulus ``E`` (Pa) and Poisson ratio ``nu``.

    Parameters
    ----------
    E : float
        The particles' Young's modulus, Pa.
    nu : float
        Their Poisson ratio.
    mu : float, optional
        Coulomb friction coefficient (default 0).
    restitution : float, optional
        Normal restitution coefficient, 0..1 (default 1).
    ref_overlap : float, optional
        Overlap / R* taken for the stable step of contacts not yet loaded (default 0.01).

    Wall material keys: ``E``, ``nu`` (default rigid), ``mu``.
    """

    name = "hertz_mindlin"
    n_history = 3
    wall_material_keys = ("E", "nu", "mu")
    _keys = ("E", "nu", "mu", "restitution", "ref_overlap")

    def __init__(self, **kw):
        check_known("HertzMindlinLaw", kw.keys(), self._keys)
        self.E = positive("HertzMindlinLaw", "E", kw.get("E", float("nan")))
        self.nu = in_range("HertzMindlinLaw", "nu", kw.get("nu", 0.25), -0.99, 0.4999)
        self.mu = positive("HertzMindlinLaw", "mu", kw.get("mu", 0.0), allow_zero=True)
        self.e = in_range("HertzMindlinLaw", "restitution", kw.get("restitution", 1.0), 0.0, 1.0)
        dref = positive("HertzMindlinLaw", "ref_overlap", kw.get("ref_overlap", 0.01))
        self.alpha = alpha_from_restitution(self.e)
        self.params = np.array(
            [
                _estar(self.E, self.nu, self.E, self.nu),
                _gstar(self.E, self.nu, self.E, self.nu),
                self.mu,
                self.alpha,
                dref,
            ]
        )
        self.kw = dict(kw)
        self.pair_force = _hertz_pair_force
        self.pair_stiffness = _hertz_pair_stiffness

    @property
    def history_flip(self):
        return -np.ones(3)

    def wall_params(self, material=None):
        material = material or {}
        check_known("HertzMindlinLaw wall material", material.keys(), self.wall_material_keys)
        Ew = positive("wall material", "E", material.get("E", float("inf")), allow_inf=True)
        nuw = in_range("wall material", "nu", material.get("nu", 0.25), -0.99, 0.4999)
        p = self.params.copy()
        p[_ESTAR] = _estar(self.E, self.nu, Ew, nuw)
        p[_GSTAR] = _gstar(self.E, self.nu, Ew, nuw)
        if "mu" in material:
            p[_MU] = positive("wall material", "mu", material["mu"], allow_zero=True)
        return p

    def describe(self):
        return {"law": self.name, **self.kw, "alpha": self.alpha}


@njit(cache=True, inline="always")
def _rstar(Ri, Rj):
    if Rj <= 0.0:
        return Ri
    return Ri * Rj / (Ri + Rj)


@njit(cache=True)
def _hertz_pair_stiffness(p, Ri, Rj, delta):
    rs = _rstar(Ri, Rj)
    d = max(delta, p[_DREF] * rs)
    root = math.sqrt(rs * d)
    return 2.0 * p[_ESTAR] * root, 8.0 * p[_GSTAR] * root


@njit(cache=True, inline="always")
def _hertz_pair_force(p, Ri, Rj, inv_mi, inv_mj, delta, n0, n1, n2, vn, vt0, vt1, vt2, dt, hist, k):
    if delta <= 0.0:
        hist[k, 0] = 0.0
        hist[k, 1] = 0.0
        hist[k, 2] = 0.0
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    rs = _rstar(Ri, Rj)
    K = (4.0 / 3.0) * p[_ESTAR] * math.sqrt(rs)
    fel = K * delta * math.sqrt(delta)
    inv_sum = inv_mi + inv_mj
    meff = 1.0 / inv_sum if inv_sum > 0.0 else 0.0
    c_n = p[_ALPHA] * math.sqrt(meff * K) * delta**0.25
    fn = max(fel - c_n * vn, 0.0)  # no tension: friction then equals mu times the normal impulse
    kt = 8.0 * p[_GSTAR] * math.sqrt(rs * delta)
    f0, f1, f2, d_t, e_t = tangential_spring(
        hist, k, kt, 0.0, p[_MU] * max(fn, 0.0), vt0, vt1, vt2, n0, n1, n2, dt
    )
    e = 0.4 * fel * delta + e_t
    return fn, f0, f1, f2, e, (fel - fn) * vn * dt, d_t
