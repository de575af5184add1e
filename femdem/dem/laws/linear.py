"""Linear spring contact with Coulomb friction and an optional dashpot (PFC conventions).

Stiffness either given directly (``kn`` N/m) or from an effective modulus as in PFC's
deformability method: kn = pi E_mod r_min^2 / L with L = R1 + R2 (ball-ball) or R1
(ball-wall), r_min = min(R1, R2). ks = kn / kappa. Normal damping either from a
restitution coefficient e (critical ratio beta = -ln e / sqrt(pi^2 + ln^2 e), c = 2 beta
sqrt(m* kn), exact for a linear pair) or as gamma_n * m* (N s/m); tangential dashpot
gamma_t * m*.
"""

import math

import numpy as np
from numba import njit

from ...errors import InputError, check_known, in_range, positive
from .base import ContactLaw, tangential_spring

# Layout of the parameter array.
P_KN, P_KS_RATIO, P_EMOD, P_MU, P_BETA, P_GN, P_GT, P_GA = range(8)


def beta_from_restitution(e):
    """Damping ratio of a linear spring-dashpot pair that rebounds with restitution e."""
    if e <= 0.0:
        return 1.0
    if e >= 1.0:
        return 0.0
    le = math.log(e)
    return -le / math.sqrt(math.pi**2 + le * le)


class LinearLaw(ContactLaw):
    """Linear contact law (N/m stiffnesses), Coulomb friction ``mu``.

    Parameters
    ----------
    kn : float
        Normal stiffness, N/m; or
    E_mod : float
        Pa, for a pair's kn = pi E_mod R (R the smaller radius; PFC's linear model).
    kappa : float, optional
        kn / ks (default 1); or ``ks`` (N/m, with ``kn``).
    mu : float, optional
        Coulomb friction coefficient (default 0).
    restitution : float, optional
        Normal restitution coefficient, 0 < e <= 1; or
    gamma_n, gamma_t : float, optional
        Dashpot rates, 1/s, times the pair's effective mass.
    g_a : float, optional
        The far-field activation gap of the soft-rock model, m (docs/theory.md): a pair whose
        surface gap is at most g_a carries the compressive force kn (g_a - gap), never tension,
        with Coulomb friction; the neighbour search grows by g_a (particle-wall contacts keep
        g_a = 0).

    Wall material keys: ``mu`` (wall friction; default the particles'), ``E_mod`` (Pa: the
    wall contact's kn = pi E_mod R, R the particle radius) and ``kappa`` (its kn/ks).
    """

    name = "linear"
    n_history = 3
    wall_material_keys = ("mu", "E_mod", "kappa")
    _keys = ("kn", "ks", "E_mod", "kappa", "mu", "restitution", "gamma_n", "gamma_t", "g_a")

    def __init__(self, **kw):
        check_known("LinearLaw", kw.keys(), self._keys)
        p = np.zeros(8)
        if ("kn" in kw) == ("E_mod" in kw):
            raise InputError("LinearLaw: give exactly one of 'kn' (N/m) or 'E_mod' (Pa).")
        if "kn" in kw:
            p[P_KN] = positive("LinearLaw", "kn", kw["kn"])
            if "ks" in kw and "kappa" in kw:
                raise InputError("LinearLaw: give 'ks' or 'kappa', not both.")
            if "ks" in kw:
                p[P_KS_RATIO] = positive("LinearLaw", "ks", kw["ks"], allow_zero=True) / p[P_KN]
            else:
                p[P_KS_RATIO] = 1.0 / positive("LinearLaw", "kappa", kw.get("kappa", 1.0))
        else:
            if "ks" in kw:
                raise InputError("LinearLaw: with 'E_mod' give 'kappa' (kn/ks), not 'ks'.")
            p[P_EMOD] = positive("LinearLaw", "E_mod", kw["E_mod"])
            p[P_KS_RATIO] = 1.0 / positive("LinearLaw", "kappa", kw.get("kappa", 1.0))
        p[P_MU] = positive("LinearLaw", "mu", kw.get("mu", 0.0), allow_zero=True)
        if "restitution" in kw and ("gamma_n" in kw or "gamma_t" in kw):
            raise InputError("LinearLaw: give 'restitution' or 'gamma_n'/'gamma_t', not both.")
        if "restitution" in kw:
            p[P_BETA] = beta_from_restitution(
                in_range("LinearLaw", "restitution", kw["restitution"], 0.0, 1.0)
            )
        p[P_GN] = positive("LinearLaw", "gamma_n", kw.get("gamma_n", 0.0), allow_zero=True)
        p[P_GT] = positive("LinearLaw", "gamma_t", kw.get("gamma_t", 0.0), allow_zero=True)
        p[P_GA] = positive("LinearLaw", "g_a", kw.get("g_a", 0.0), allow_zero=True)
        self.interaction_range = float(p[P_GA])  # the list pays for g_a only when it is set
        self.params = p
        self.kw = dict(kw)
        self.pair_force = linear_pair_force
        self.pair_stiffness = _linear_pair_stiffness

    @property
    def history_flip(self):
        return -np.ones(3)

    def wall_params(self, material=None):
        """Particle-wall parameters: these, without far field, with the wall's ``mu``
        (also serves laws that keep the linear values first, e.g. BondDamageLaw)."""
        material = material or {}
        owner = f"{type(self).__name__} wall material"
        check_known(owner, material.keys(), self.wall_material_keys)
        p = self.params.copy()
        p[P_GA] = 0.0
        if "mu" in material:
            p[P_MU] = positive(owner, "mu", material["mu"], allow_zero=True)
        if "E_mod" in material:
            p[P_EMOD] = positive(owner, "E_mod", material["E_mod"])
            p[P_KN] = 0.0
        if "kappa" in material:
            p[P_KS_RATIO] = 1.0 / positive(owner, "kappa", material["kappa"])
        return p

    def describe(self):
        return {"law": self.name, **self.kw}


@njit(cache=True, inline="always")
def linear_kn(p, Ri, Rj):
    if p[P_EMOD] == 0.0:
        return p[P_KN]
    if Rj <= 0.0:  # wall
        return math.pi * p[P_EMOD] * Ri
    rmin = min(Ri, Rj)
    return math.pi * p[P_EMOD] * rmin * rmin / (Ri + Rj)


@njit(cache=True)
def _linear_pair_stiffness(p, Ri, Rj, delta):
    kn = linear_kn(p, Ri, Rj)
    return kn, kn * p[P_KS_RATIO]


@njit(cache=True, inline="always")
def linear_pair_force(p, Ri, Rj, inv_mi, inv_mj, delta, n0, n1, n2, vn, vt0, vt1, vt2, dt, hist, k):
    ga = p[P_GA]
    delta = delta + ga  # far field: the spring starts at gap = g_a
    if delta <= 0.0:
        hist[k, 0] = 0.0
        hist[k, 1] = 0.0
        hist[k, 2] = 0.0
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    kn = linear_kn(p, Ri, Rj)
    kt = kn * p[P_KS_RATIO]
    inv_sum = inv_mi + inv_mj
    meff = 1.0 / inv_sum if inv_sum > 0.0 else 0.0
    c_n = p[P_GN] * meff
    if p[P_BETA] > 0.0:
        c_n += 2.0 * p[P_BETA] * math.sqrt(meff * kn)
    c_t = p[P_GT] * meff
    fn = kn * delta - c_n * vn
    if ga > 0.0 and fn < 0.0:
        fn = 0.0  # the far field never pulls
    mu_fn = p[P_MU] * max(fn, 0.0)
    f0, f1, f2, d_t, e_t = tangential_spring(hist, k, kt, c_t, mu_fn, vt0, vt1, vt2, n0, n1, n2, dt)
    e = 0.5 * kn * delta * delta + e_t
    return fn, f0, f1, f2, e, -(fn - kn * delta) * vn * dt, d_t
