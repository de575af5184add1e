"""The soft-rock contact law of Zheng, Previtali, Ciantia & Knappett (docs/theory.md, section 2):
damage-plasticity bonds between grains installed at the start, an unbonded linear contact
with Coulomb friction and the far-field activation gap g_a for every other pair (and for a
pair once its bond has broken), and the spin of a grain locked once it has no intact bond.

A bond carries a normal force, a shear force and a bending moment in the contact plane (all
through ``softrock.bond.bond_update``) and an elastic twisting moment, so this law needs the
relative rotation of the grains and hands a pair moment back: it has its own pair kernel
(``bonded_pair_forces``) with the same race-free layout as ``kernels.pair_forces``.
Particle-wall contacts are the unbonded linear law without far field.

Kinematics (PFC's incremental parallel bond): per step the elongation increment is
vn dt, the shear increment the tangential relative velocity of the contact points times
dt, the bending and twisting increments the tangential and normal parts of (w_j - w_i) dt.
The shear force and bending moment are kept as global vectors in the bond state, turned
onto the current contact plane each step, and updated there with the global components of
the increments (the update depends on magnitudes and directions only, so it needs no basis
of the plane); the plastic displacements are global vectors too.

Choices where the paper is silent:
- Twisting: elastic moment k̄s 2I theta_t, degraded with the bond by g(D); its stored
  energy is released as the bond is damaged. Not in the yield function.
- The unbonded contact and the bond, ``handover=``: the paper says "while a bond is intact
  and undamaged there is no extra unbonded force" and "the bond breaks when D > 0.99 ...
  the pair continues as an unbonded linear contact". ``"break"``: a bonded pair
  has only its bond; in the step it breaks the unbonded linear contact with far field
  takes over from the actual gap, kn (g_a - gap), never tensile, Coulomb friction.
  ``"damage"`` (default): as the authors' PFC model and example decks (public repository
  mociantia/Itasca-Bond-Damage-dll: the linear part acts while ``D > 0``, and the decks set
  ``lin_mode 1``, PFC's incremental normal force) do: the unbonded contact joins beside the
  bond as soon as it is damaged, and its normal force counts from the gap at that moment
  (zero force then, kn per metre of further approach, never tensile, the start lowered as
  the pair opens, so a pair that opened past g_a is the plain contact again). Either way
  the bond's own force fades to zero at the break (bond_damage.degradation). With "break"
  the unbonded force switches on at once (kn g_a for touching grains: 0.42 N for two
  100 um Maastricht grains, 2.5 sigma_c A); the strain energy it starts with is booked in
  the ledger as ``work_bond_handover`` (energy put in by the model, not by a wall), so the
  books still close; once breakage starts it cascades (the far-field pushes break the
  neighbours' bonds), which is why "damage" is the default. (Switching on at first damage
  with the total force kn (g_a - gap) cascaded worse: triaxial runs at 1 and 2.5 MPa lost
  99.9 % of their bonds before any peak.)
  Two smoother handovers were tried and
  dropped: starting the unbonded contact from the overlap at the break hides the far field
  from every broken pair (isotropic compression then differs little with and without it);
  letting the damaged fraction (1 - g) act as unbonded contact made a crushed 64-grain
  block lose all 144 bonds (73 with the overlap start).
- Graded samples (``femdem.dem.grading``): a pair's u_c, g_a and bond reach are the rock's
  times (g_i + g_j) / 2, g the grains' ``Particles.length_scale`` (docs/theory.md, "Upscaling
  by S"); with every g = 1 the kernel's arithmetic is the ungraded one to the bit.
- Failure mode of a broken bond: the largest of the damage measures (normal, shear,
  bending); a normal failure is tension or compression by the sign of the bond's last
  normal force. A bond stretched beyond the list reach (g_b + 6 u_c) breaks in tension.
"""

import math

import numpy as np
from numba import njit, prange

from ...errors import InputError, check_known, positive
from ..binding import bind
from ..kernels import (
    N_OUT,
    O_ACTIVE,
    O_BOND_DISS,
    O_DN,
    O_DT,
    O_EVENTS,
    O_HANDOVER,
    O_INTACT,
    O_STRAIN,
    O_UNCONVERGED,
    contact_kinematics,
    write_pair_record,
    write_row_sums,
)
from ..laws.base import ContactLaw, rotate_tangent
from ..laws.linear import P_GA, P_KS_RATIO, LinearLaw, linear_kn, linear_pair_force
from . import bond as B
from .bonds import BondBook
from .calibration import SoftRock

# parameter layout: the linear law's 8 values, then the bond material
(
    _E_BOND,
    _KAPPA_BOND,
    _ST,
    _SC,
    _C,
    _UCT,
    _UCC,
    _UCS,
    _THC,
    _LAM,
    _BOND_REACH,
    _ON_DAMAGE,
    _AUTHORS,
    N_PARAMS,
) = range(8, 22)
# history layout per list entry
H_SPRING = 0  # unbonded tangential spring force on j (3), N
H_BOND = 3  # 1 intact bond, -1 broken bond, 0 never bonded
H_S = 4  # bond state (softrock.bond's N_S values: forces and moments global)
H_T = H_S + B.N_S  # effective twisting moment, N m
H_OFF = H_T + 1  # handover="damage": the overlap (+ g_a) at switch-on, m; the unbonded
N_HIST = H_OFF + 1  # normal force counts from it (PFC's incremental linear mode)
# broken-bond modes
MODES = ("tension", "compression", "shear", "bending")
TENSION, COMPRESSION, SHEAR, BENDING = 1, 2, 3, 4


class BondDamageLaw(ContactLaw):
    """The soft-rock law of bonds that damage and break, with far-field interaction.

    Parameters
    ----------
    rock : femdem.dem.softrock.SoftRock, optional
        The rock's parameters (default: the Maastricht calcarenite calibration).
    far_field : bool, optional
        False drops the activation gap g_a (the paper's Fig. 1 comparison; default True).
    lock_spins : bool, optional
        False lets grains without bonds rotate (default True: locked).
    lam : float, optional
        The bond radius multiplier λ̄ (default 1).
    u_c_compression, u_c_shear : float, optional
        Softening lengths of compression and shear, m (default: the rock's u_c).
    restitution : float, optional
        Normal restitution of the unbonded contacts (default: undamped).
    handover : "damage" or "break", optional
        When and how the unbonded contact joins a bonded pair (module doc; default "damage",
        the authors' model).
    update : "closest-point" or "authors", optional
        The plastic update: the return onto the yield surface (default, softrock.bond's
        bond_update) or the authors' per-component capped flow (bond_update_authors, whose
        bending term depends on the length unit).

    Bonds are installed by ``Simulation.install_bonds`` and kept by ``softrock.bonds.BondBook``."""

    name = "bond_damage"
    n_history = N_HIST
    output_slots = ContactLaw.output_slots + (
        "dissipated_bond",
        "events",
        "intact_bonds",
        "unconverged",
        "handover",
    )
    pair_events = True  # the bonds that broke, by mode (1..4)
    reads_length_scale = True  # u_c, g_a and the bond reach per pair (a graded sample)
    bond_slot = H_BOND  # per-pair state: 1 bonded, -1 broken, 0 never bonded
    bond_state_slot = H_S  # first of the bond's N_S state values (softrock.bond)
    break_modes = MODES  # names of the break modes 1..4 that ``events`` reports
    # a bonded pair costs some seven linear ones, so threads pay from a tenth of the linear
    # law's scene size (docs/performance.md: the default pile's jacking)
    parallel_min = 200
    wall_material_keys = LinearLaw.wall_material_keys
    _keys = (
        "far_field",
        "lock_spins",
        "lam",
        "u_c_compression",
        "u_c_shear",
        "restitution",
        "handover",
        "update",
    )

    def __init__(self, rock=None, **kw):
        check_known("BondDamageLaw", kw.keys(), self._keys)
        rock = SoftRock() if rock is None else rock
        if not isinstance(rock, SoftRock):
            raise InputError("BondDamageLaw: 'rock' must be a femdem.dem.softrock.SoftRock.")
        self.rock = rock
        self.lock_spins = bool(kw.get("lock_spins", True))
        far = bool(kw.get("far_field", True))
        lin = {
            "E_mod": rock.E_mod,
            "kappa": rock.kappa,
            "mu": rock.mu,
            "g_a": rock.g_a if far else 0.0,
        }
        if "restitution" in kw:
            lin["restitution"] = kw["restitution"]
        self.linear = LinearLaw(**lin)
        p = np.zeros(N_PARAMS)
        p[:8] = self.linear.params
        p[_E_BOND], p[_KAPPA_BOND] = rock.E_bond, rock.kappa_bond
        p[_ST], p[_SC], p[_C] = rock.sigma_t, rock.sigma_c, rock.cohesion
        p[_UCT] = rock.u_c
        p[_UCC] = positive("BondDamageLaw", "u_c_compression", kw.get("u_c_compression", rock.u_c))
        p[_UCS] = positive("BondDamageLaw", "u_c_shear", kw.get("u_c_shear", rock.u_c))
        p[_THC] = rock.theta_c
        p[_LAM] = positive("BondDamageLaw", "lam", kw.get("lam", 1.0))
        handover = kw.get("handover", "damage")
        if handover not in ("break", "damage"):
            raise InputError(
                "BondDamageLaw: 'handover' must be 'break' (unbonded contact once a bond breaks) "
                "or "
                f"'damage' (beside a damaged bond, as the authors' PFC model), got {handover!r}."
            )
        p[_ON_DAMAGE] = 1.0 if handover == "damage" else 0.0
        update = kw.get("update", "closest-point")
        if update not in ("closest-point", "authors"):
            raise InputError(
                "BondDamageLaw: 'update' must be 'closest-point' (the return onto the yield "
                "surface, "
                "the default) or 'authors' (the plastic update of the authors' PFC model), got "
                f"{update!r}."
            )
        p[_AUTHORS] = 1.0 if update == "authors" else 0.0
        self.update = update
        # a bond breaks in tension after about ln(100) u_c of plastic elongation: a bonded
        # pair stays within g_b + 6 u_c, which the neighbour list must reach
        p[_BOND_REACH] = rock.g_b + 6.0 * max(p[_UCT], p[_UCC], p[_UCS])
        self.params = p
        self.interaction_range = float(max(p[P_GA], p[_BOND_REACH]))
        self.kw = dict(kw)
        self.pair_force = linear_pair_force  # walls: unbonded linear
        self.pair_stiffness = _bonded_pair_stiffness
        self.pair_springs = _bonded_pair_springs

    def pair_kernel(self, parallel=True):
        """The soft-rock pair kernel (pair moments, bond state, broken-bond events); its
        serial copy keeps reference counting (it allocates per chunk)."""
        return bonded_pair_forces("threaded" if parallel else "serial")

    def attach(self, sim):
        return BondBook(self, sim)

    @property
    def history_flip(self):
        f = np.ones(N_HIST)
        f[H_SPRING : H_SPRING + 3] = -1.0
        # the shear force, bending moment and plastic displacements: relative vectors of j on i
        for s in (B.S_V0, B.S_M0, B.S_USP0, B.S_THP0):
            f[H_S + s : H_S + s + 3] = -1.0
        return f  # N, damage, u_n^p and the twist keep their sign when i and j swap

    wall_params = LinearLaw.wall_params  # the linear values come first in params

    def describe(self):
        return {
            "law": self.name,
            **{k: v for k, v in vars(self.rock).items() if k != "psd"},
            "update": self.update,
            **self.kw,
        }


@njit(cache=True)
def _bonded_pair_stiffness(p, Ri, Rj, delta):
    """Bounds for the stable step: a pair within reach may be bonded, so it counts with the
    larger of the bond's and the unbonded contact's normal stiffness, and its bending
    spring (k̄n I per R̄^2 of lever, at most kn/4) adds to the tangential one."""
    kn = linear_kn(p, Ri, Rj)
    kt = kn * p[P_KS_RATIO]
    if Rj <= 0.0:
        return kn, kt
    rb = p[_LAM] * min(Ri, Rj)
    knb = p[_E_BOND] / (Ri + Rj) * math.pi * rb * rb
    ksb = knb / p[_KAPPA_BOND]
    rmin = min(Ri, Rj)
    bend = knb * rb * rb / (4.0 * rmin * rmin)
    twist = ksb * rb * rb / (2.0 * rmin * rmin)
    return max(kn, knb), max(kt, ksb) + bend + twist


@njit(cache=True)
def _bonded_pair_springs(p, Ri, Rj, delta):
    """The springs a pair within reach may have before the next list rebuild (for the
    eigenvalue step bound, ``femdem.dem.eigen_step``): the larger of the bond's and the
    unbonded contact's normal and shear stiffness (N/m), and the bond's bending and twisting
    stiffness (N m / rad): kb = k̄n I = kn_b R̄^2 / 4, ktw = k̄s 2I = ks_b R̄^2 / 2."""
    kn = linear_kn(p, Ri, Rj)
    kt = kn * p[P_KS_RATIO]
    rb = p[_LAM] * min(Ri, Rj)
    knb = p[_E_BOND] / (Ri + Rj) * math.pi * rb * rb
    ksb = knb / p[_KAPPA_BOND]
    return max(kn, knb), max(kt, ksb), 0.25 * knb * rb * rb, 0.5 * ksb * rb * rb


def bonded_pair_forces(kind="threaded"):
    """The soft-rock pair kernel (``_bonded_pair_forces``), threaded or serial; cached on disk
    under a name that changes with any edit of ``femdem.dem``'s sources (``binding.bind``),
    as Numba's own cache does not see edits of the modules it inlines from (bond.py, the
    linear law, kernels.py)."""
    return bind(_bonded_pair_forces, kind)


def _bonded_pair_forces(
    p,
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
    fi,
    ti,
    nci,
    events,
    reach,
    dt,
    bounds,
    out,
):
    """Forces and moments of all listed pairs under the soft-rock law; ``cf[k]`` gets the
    force on j (3) and the torque on j (3), ``fi``, ``ti``, ``nci`` each particle's own side
    summed over its row (force, torque, touching pairs). ``events[k]`` is set to the
    mode (1..4) of a bond that broke this step. ``out[c]`` gets the N_OUT slots of chunk c
    (strain energy, normal/tangential contact dissipation, active pairs, bond dissipation,
    bonds broken, intact bonds, return mappings that fell back), chunk c being the particles
    ``bounds[c]:bounds[c + 1]``."""
    # an empty length_scale: every grain's scale is 1 (Simulation.pair_scales), so the pair
    # lengths are the law's and the bond material is set once a chunk, not once a bonded pair
    graded = length_scale.shape[0] > 0
    # each chunk's bond parameters in its own row, filled by plain loops before the parallel
    # one: made with np.zeros here, the buffer is a parallel loop of its own, and the threaded
    # kernel then differed from the serial one even on one thread (its fusion with the chunks'
    # loop is the likely cause; docs/performance.md)
    pbs = np.empty((bounds.shape[0] - 1, B.N_P))
    for c in range(bounds.shape[0] - 1):
        for q in range(B.N_P):
            pbs[c, q] = 0.0
        if not graded:
            B.set_material(pbs[c], p[_ST], p[_SC], p[_C], p[_UCT], p[_UCC], p[_UCS], p[_THC])
    for c in prange(bounds.shape[0] - 1):
        i0 = bounds[c]
        i1 = bounds[c + 1]
        # chunk sums in scalars, as in the shared pair kernel (no array per chunk)
        e_strain = d_n = d_t = n_active = d_bond = n_events = n_intact = n_unconv = e_hand = 0.0
        pb = pbs[c]
        for i in range(i0, i1):
            ri = r[i]
            si = length_scale[i] if graded else 1.0
            Fi0 = Fi1 = Fi2 = Ti0 = Ti1 = Ti2 = 0.0
            nc = 0
            for k in range(row_start[i], row_start[i + 1]):
                j = nbr[k]
                bonded = hist[k, H_BOND] == 1.0
                d0 = x[j, 0] - x[i, 0]
                d1 = x[j, 1] - x[i, 1]
                d2 = x[j, 2] - x[i, 2]
                dd = d0 * d0 + d1 * d1 + d2 * d2
                rsum = ri + r[j]
                # the pair's lengths: the law's times the mean of the grains' scales (module
                # doc); exactly the law's in an ungraded sample (scale 1 times x is x), where
                # ``reach`` is the one reach, and in a graded one the law's own
                sij = 0.5 * (si + length_scale[j]) if graded else 1.0
                cut = rsum + reach * sij
                if (
                    dd == 0.0
                    or (inv_m[i] == 0.0 and inv_m[j] == 0.0)
                    or (not bonded and dd >= cut * cut)
                ):
                    if touch[k]:
                        touch[k] = 0
                        if not bonded:
                            for h in range(hist.shape[1]):
                                hist[k, h] = 0.0
                    continue
                n0, n1, n2, delta, ai, aj, vr0, vr1, vr2, vn = contact_kinematics(
                    v, w, i, j, ri, r[j], d0, d1, d2, dd
                )
                g_a_pair = p[P_GA] * sij
                ga_shift = g_a_pair - p[P_GA]  # linear_pair_force adds the law's g_a itself
                bond_reach = p[_BOND_REACH] * sij
                vt0 = vr0 - vn * n0
                vt1 = vr1 - vn * n1
                vt2 = vr2 - vn * n2
                M0 = 0.0  # pair moment on i (on j: minus it), N m
                M1 = 0.0
                M2 = 0.0
                if bonded:
                    if graded:  # the softening lengths of this pair
                        B.set_material(
                            pb,
                            p[_ST],
                            p[_SC],
                            p[_C],
                            p[_UCT] * sij,
                            p[_UCC] * sij,
                            p[_UCS] * sij,
                            p[_THC],
                        )
                    B.set_geometry(pb, ri, r[j], p[_E_BOND], p[_KAPPA_BOND], p[_LAM])
                    rb = pb[B.P_RB]
                    s = hist[k, H_S : H_S + B.N_S]
                    # the shear force and bending moment turned onto the current contact plane
                    s[B.S_V0], s[B.S_V1], s[B.S_V2] = rotate_tangent(
                        s[B.S_V0], s[B.S_V1], s[B.S_V2], n0, n1, n2
                    )
                    s[B.S_M0], s[B.S_M1], s[B.S_M2] = rotate_tangent(
                        s[B.S_M0], s[B.S_M1], s[B.S_M2], n0, n1, n2
                    )
                    # relative rotation increment of j with respect to i
                    th0 = (w[j, 0] - w[i, 0]) * dt
                    th1 = (w[j, 1] - w[i, 1]) * dt
                    th2 = (w[j, 2] - w[i, 2]) * dt
                    tht = th0 * n0 + th1 * n1 + th2 * n2
                    thb0 = th0 - tht * n0
                    thb1 = th1 - tht * n1
                    thb2 = th2 - tht * n2
                    D_before = s[B.S_D]
                    g0 = B.degradation(D_before)
                    if p[_AUTHORS] != 0.0:
                        Nf, V0, V1, V2, Mb0, Mb1, Mb2, D, fval, diss, conv, e = (
                            B.bond_update_authors(
                                pb, s, vn * dt, vt0 * dt, vt1 * dt, vt2 * dt, thb0, thb1, thb2
                            )
                        )
                    else:
                        Nf, V0, V1, V2, Mb0, Mb1, Mb2, D, fval, diss, conv, e = B.bond_update(
                            pb, s, vn * dt, vt0 * dt, vt1 * dt, vt2 * dt, thb0, thb1, thb2
                        )
                    # elastic twist, degraded with the bond; damage releases its energy
                    ktw = pb[B.P_KS] * 0.5 * rb * rb  # k̄s 2I = ks_bond * R̄^2 / 2
                    Te = hist[k, H_T] + ktw * tht
                    hist[k, H_T] = Te
                    g = B.degradation(D)
                    psi_t = 0.5 * Te * Te * pb[B.P_CT]
                    e += g * psi_t
                    diss += (g0 - g) * psi_t
                    if not conv:
                        n_unconv += 1.0
                    # force on j: tension pulls j back along -n; shear opposes j's slip
                    fn = -Nf
                    f0 = -V0
                    f1 = -V1
                    f2 = -V2
                    edt = 0.0
                    on_damage = p[_ON_DAMAGE] > 0.0
                    if (on_damage and D > 0.0) or D > B.D_BREAK:
                        # the unbonded contact (with far field) beside a damaged bond
                        # (handover="damage") or in its place once broken (module doc)
                        first = not (on_damage and D_before > 0.0)
                        if on_damage:
                            if first:
                                # (it starts from zero force)
                                hist[k, H_OFF] = max(delta + g_a_pair, 0.0)
                            hist[k, H_OFF] = max(min(hist[k, H_OFF], delta + g_a_pair), 0.0)
                        fu, u0, u1, u2, eu, dnu, dtu = linear_pair_force(
                            p,
                            ri,
                            r[j],
                            inv_m[i],
                            inv_m[j],
                            delta - hist[k, H_OFF] + ga_shift,
                            n0,
                            n1,
                            n2,
                            vn,
                            vt0,
                            vt1,
                            vt2,
                            dt,
                            hist,
                            k,
                        )
                        fn += fu
                        f0 += u0
                        f1 += u1
                        f2 += u2
                        e += eu
                        d_n += 0.5 * (share[i] + share[j]) * dnu
                        edt = dtu
                        if first:
                            # a force that appears at once: the leapfrog's work sum books the
                            # new normal spring from k delta(t - dt) delta(t) / 2, i.e. e_u
                            # less half the force times the last overlap increment (-vn dt)
                            e_hand += 0.5 * (share[i] + share[j]) * (eu + 0.5 * fu * vn * dt)
                    Tt = g * Te
                    M0 = Mb0 + Tt * n0
                    M1 = Mb1 + Tt * n1
                    M2 = Mb2 + Tt * n2
                    edn = diss
                    gap = -delta
                    if D > B.D_BREAK or gap > bond_reach:
                        hist[k, H_BOND] = -1.0
                        mode = TENSION
                        if gap <= bond_reach:
                            if s[B.S_KB] >= s[B.S_KN] and s[B.S_KB] >= s[B.S_KS]:
                                mode = BENDING
                            elif s[B.S_KS] >= s[B.S_KN]:
                                mode = SHEAR
                            elif s[B.S_N] < 0.0:
                                mode = COMPRESSION
                        if gap > bond_reach and g > 0.0:
                            # stretched out of reach: the rest of its energy goes with it
                            edn += e
                            e = 0.0
                            fn = f0 = f1 = f2 = M0 = M1 = M2 = 0.0
                        events[k] = mode
                        n_events += 1.0
                    else:
                        n_intact += 1.0
                    d_bond += 0.5 * (share[i] + share[j]) * edn
                    edn = 0.0
                else:
                    off = hist[k, H_OFF]
                    if off > 0.0:  # an ex-bond under handover="damage": lowered as the pair opens
                        off = max(min(off, delta + g_a_pair), 0.0)
                        hist[k, H_OFF] = off
                    fn, f0, f1, f2, e, edn, edt = linear_pair_force(
                        p,
                        ri,
                        r[j],
                        inv_m[i],
                        inv_m[j],
                        delta - off + ga_shift,
                        n0,
                        n1,
                        n2,
                        vn,
                        vt0,
                        vt1,
                        vt2,
                        dt,
                        hist,
                        k,
                    )
                sc = 0.5 * (share[i] + share[j])
                Fi0, Fi1, Fi2, Ti0, Ti1, Ti2 = write_pair_record(
                    cf,
                    k,
                    sc,
                    fn,
                    f0,
                    f1,
                    f2,
                    n0,
                    n1,
                    n2,
                    ai,
                    aj,
                    M0,
                    M1,
                    M2,
                    Fi0,
                    Fi1,
                    Fi2,
                    Ti0,
                    Ti1,
                    Ti2,
                )
                nc += 1
                touch[k] = 1
                e_strain += sc * e
                d_n += sc * edn
                d_t += sc * edt
                n_active += 1.0
            write_row_sums(fi, ti, nci, i, Fi0, Fi1, Fi2, Ti0, Ti1, Ti2, nc)
        for q in range(N_OUT):
            out[c, q] = 0.0
        out[c, O_UNCONVERGED] = n_unconv
        out[c, O_DN] = d_n
        out[c, O_HANDOVER] = e_hand
        out[c, O_EVENTS] = n_events
        out[c, O_INTACT] = n_intact
        out[c, O_BOND_DISS] = d_bond
        out[c, O_STRAIN] = e_strain
        out[c, O_DT] = d_t
        out[c, O_ACTIVE] = n_active
