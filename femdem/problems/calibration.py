"""The rock's constants a pile scene needs, measured on the scene's own bonded rock and
cached: Young's modulus and Poisson's ratio from small-strain tests on a cube at p0 (the far
field's elastic constants), and c, phi from triaxial peaks (the cavity-expansion check).

``Calibration(scene)`` is the one object that measures and caches them (JSON files beside the
samples, under the cache folder of femdem.io.cache); the tests it runs are the element tests'
(``femdem.problems.element_tests``)."""

import json
import math
import os

import numpy as np

from ..io.atomic import write_atomically
from ..io.cache import SAMPLES, samples_dir
from .cavity import mohr_coulomb_fit
from .element_tests import TriaxialCell, rock_sample, triaxial

# the cached constants' method: 2 holds the cube at p0 until at rest before the test; 1 tested
# it as soon as its stresses were within 1 % of p0, while it still crept (docs/pile.md)
ELASTIC_METHOD = 2


def settle_at_rest(cell, p0, tol, chunk=500, max_chunks=60):
    """Hold every wall of a consolidated TriaxialCell under servo at ``p0`` (Pa) until no axis
    strains by more than ``tol`` over ``chunk`` steps; returns the steps taken. A sample whose
    stresses have just reached p0 within 1 % still creeps, by as much as a small-strain test's
    lateral strain (docs/pile.md)."""
    cell.servo(range(3), p0, vmax=cell.consolidation_speed())
    cell.set_reference()
    last = cell.strains()
    for k in range(max_chunks):
        cell.sim.run(chunk)
        e = cell.strains()
        if np.max(np.abs(e - last)) < tol:
            return (k + 1) * chunk
        last = e
    raise RuntimeError(
        f"pile: the small-strain cube did not come to rest at {p0:.4g} Pa within "
        f"{max_chunks * chunk} "
        f"steps (it still strains by {np.max(np.abs(e - last)):.2e} per {chunk} steps); raise S or "
        "'elastic_edge'."
    )


def small_strain_test(cell, axis, p0, strain, steps=4000):
    """Young's modulus (Pa) and Poisson's ratio of a TriaxialCell at rest at ``p0`` from an axial
    strain ``strain`` (negative: extension) along ``axis`` in ``steps`` steps, the other walls
    under servo at p0, then a quarter as many steps for the servo to settle."""
    edge = float(np.mean(cell.lengths()))
    cell.set_reference()
    s0 = cell.stresses()
    rate = strain / (steps * cell.sim.dt)
    lateral = tuple(a for a in range(3) if a != axis)
    cell.servo(lateral, p0, vmax=10.0 * abs(rate) * edge)
    cell.move((axis,), rate)
    cell.sim.run(steps)
    cell.move((axis,), 0.0)
    cell.sim.run(steps // 4)  # let the lateral servo settle at the final strain
    e, s = cell.strains(), cell.stresses()
    return float((s[axis] - s0[axis]) / e[axis]), float(
        -0.5 * (e[lateral[0]] + e[lateral[1]]) / e[axis]
    )


class Calibration:
    """The measured constants of a pile scene's rock, each made once and cached as JSON.

    Parameters
    ----------
    scene : femdem.problems.pile_scene.PileScene
        The scene whose rock (scale, porosity, seed, p0, the cube's size) is measured.
    cache_dir : str or None, optional
        Folder of the JSON files (default: the samples folder of femdem.io.cache; None: measure
        every time and keep nothing). The samples the tests run on are cached there too."""

    def __init__(self, scene, cache_dir=SAMPLES):
        self.scene = scene
        self.cache_dir = samples_dir(cache_dir)

    def _path(self, name):
        return os.path.join(self.cache_dir, name) if self.cache_dir else None

    def _cached(self, path, measure):
        if path and os.path.exists(path):
            with open(path) as fh:
                return json.load(fh)
        out = measure()
        if path:
            write_atomically(path, lambda fh: json.dump(out, fh, indent=1), binary=False)
        return out

    def elastic(self):
        """Young's modulus (Pa) and Poisson's ratio of the bonded rock, measured by small-strain
        triaxial tests on a cube of it (edge ``scene.elastic_edge`` d50 S) consolidated to p0 and
        held there until at rest (``settle_at_rest``): axial strain 2e-4 with the lateral walls
        under servo at p0, along each of the first ``scene.elastic_axes`` of z, x, y, averaged
        (one axis of a 450-grain cube scatters by a factor 2 between samples; the mean of three
        on 1300 grains by a few per cent). Returns a dict: E, nu, per axis, the cube's grains."""
        sc = self.scene
        key = sc.key("scale", "porosity", "seed", "p0", "elastic_edge", "elastic_axes")
        return self._cached(
            self._path(f"elastic{ELASTIC_METHOD}_{key}.json"), self._measure_elastic
        )

    def _measure_elastic(self):
        sc = self.scene
        rock, edge, strain = sc.rock, sc.elastic_edge * sc.d50, 2e-4
        Es, nus, broken, rest = [], [], 0, []
        for axis in (2, 0, 1)[: sc.elastic_axes]:
            sample = rock_sample(
                rock, [edge] * 3, porosity=sc.porosity, seed=sc.seed, cache_dir=self.cache_dir
            )
            cell = TriaxialCell(sample, rock, local_damping=0.7)
            cell.consolidate(sc.p0)
            rest.append(settle_at_rest(cell, sc.p0, tol=2.5e-4 * strain))
            E, nu = small_strain_test(cell, axis, sc.p0, strain)
            Es.append(E)
            nus.append(nu)
            broken += int(cell.broken())
        E, nu = float(np.mean(Es)), float(np.mean(nus))
        if not (E > 0 and -0.5 < nu < 0.5):
            raise RuntimeError(
                f"pile: the small-strain tests gave E = {E:.4g} Pa, nu = {nu:.3f}; the sample is "
                "too small or not at rest (raise S or 'elastic_edge')."
            )
        return {
            "E": E,
            "nu": nu,
            "E_per_axis": Es,
            "nu_per_axis": nus,
            "grains": int(sample.r.size),
            "edge_m": edge,
            "axial_strain": strain,
            "broken_bonds": broken,
            "steps_to_rest": rest,
            "method": ELASTIC_METHOD,
        }

    def far_field(self):
        """The far field's E (Pa) and nu: ``scene.far_E``, ``far_nu`` when given, else measured
        on the rock (``elastic``)."""
        if self.scene.far_E > 0:
            return {"E": self.scene.far_E, "nu": self.scene.far_nu, "given": True}
        return self.elastic()

    def strength(self, strain=0.04, rate=200.0):
        """Peak strength of the bonded rock in triaxial compression at confinements p0, 5 p0 and
        20 p0 (a prism 7 x 7 x 14 d50 S, frictionless platens, lateral servo, axial strain rate
        ``rate`` 1/s to ``strain``), and the Mohr-Coulomb envelope through the peaks: c (Pa),
        phi (degrees)."""
        key = self.scene.key("scale", "porosity", "seed", "p0") + f"_{strain:g}_{rate:g}"
        return self._cached(
            self._path(f"strength_{key}.json"), lambda: self._measure_strength(strain, rate)
        )

    def _measure_strength(self, strain, rate):
        sc = self.scene
        rock, e = sc.rock, 7.0 * sc.d50
        confinements = [sc.p0, 5.0 * sc.p0, 20.0 * sc.p0]
        peaks, grains = [], 0
        for s3 in confinements:
            sample = rock_sample(
                rock, [e, e, 2 * e], porosity=sc.porosity, seed=sc.seed, cache_dir=self.cache_dir
            )
            grains = int(sample.r.size)
            res = triaxial(TriaxialCell(sample, rock, local_damping=0.7), s3, strain, rate)
            k = int(np.argmax(res["q"]))
            peaks.append((float(res["q"][k]), float(res["eps_a"][k])))
        q = np.array([p[0] for p in peaks])
        c, phi = mohr_coulomb_fit(confinements, np.array(confinements) + q)
        return {
            "confinements_Pa": confinements,
            "q_peak_Pa": q.tolist(),
            "eps_a_peak": [p[1] for p in peaks],
            "c_Pa": c,
            "phi_deg": math.degrees(phi),
            "grains": grains,
            "strain": strain,
            "rate_per_s": rate,
        }
