"""Smoke bridging pile: n_sub 1 (the old default) against the auto n_sub, runs differing in roundoff
(far E x (1 + dE)), alternating; prints mean force over the loaded rows and over the depth."""
import json, sys, time
import numpy as np
from mpi4py import MPI
from femdem.problems.pile import PileRun, PileScene, SMOKE

quiet = lambda *a, **k: None
E0 = None
out = []
for dE in (0.0, 1e-6, -1e-6, 2e-6, -2e-6):
    for n_sub in (1, 0):
        kw = dict(SMOKE)
        if E0 is not None:
            kw.update(far_E=E0 * (1 + dE), far_nu=nu0)
        kw["n_sub"] = n_sub
        run = PileRun(PileScene(**kw), backend="fem", handshake="bridging", comm=MPI.COMM_SELF, log=quiet)
        if E0 is None:
            E0, nu0 = run.elastic["E"], run.elastic["nu"]
            if dE == 0.0 and n_sub == 1:
                pass
        t = time.perf_counter()
        rows = run.run(records=219)
        F = np.array([r["F_total_N"] for r in rows])
        loaded = F[F > 0]
        rec = dict(dE=dE, n_sub=run.cp.n, steps=run.sim.steps, jack_s=run.t_jack,
                   mean_loaded=float(loaded.mean()), mean_depth=float(run.mean_force(0.0, 10.0)),
                   F_last=float(F[-1]), timers={k: float(v) for k, v in run.sim.timers.items()},
                   E=E0)
        out.append(rec)
        print(json.dumps(rec), flush=True)
json.dump(out, open("/tmp/brg_floor.json", "w"), indent=1)
