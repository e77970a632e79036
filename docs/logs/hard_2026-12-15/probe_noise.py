"""Probe: is the 8-granule closed-die curve (the slow five-row round trip's packing, the
issue-15 defaults, selective mass scaling on) noisy in the table? Rows 3-4 of the true table
scaled by 1 + 1e-6, 1e-3, 0.05 (the fit's FD step): the curve's change over the step size.
probe_noise_on.txt was run at 398a590, whose forward model ran 0.005 in density past the
target's end, hence the true table's nonzero misfit there (0 since; probe_margin.py).
Run: PYTHONPATH=src NUMBA_NUM_THREADS=1 python docs/logs/hard_2026-12-15/probe_noise.py on"""
import sys, time, json
from dataclasses import replace
import numpy as np
from mpfem.compaction import CompactionSpec, CompactionTest
from mpfem.compaction.hardening import CompactionForward, TargetCurve
from mpfem.mesh.packing import mesh_packing, random_packing

cms = sys.argv[1] == "on"
TRUE = np.array(((0.0, 30.0), (0.05, 40.0), (0.15, 55.0), (0.3, 70.0), (0.6, 85.0)))
packing, _ = mesh_packing(random_packing(8, seed=1, radius=0.3), size=0.2)
spec = CompactionSpec(path="closed-die", contact_mass_scaling=None if cms else False)
fw = CompactionForward(spec, packing=packing, workers=1)
rd = np.linspace(fw.rd0 + 0.03, 0.65, 30)
t0 = time.process_time()
tgt = CompactionTest(replace(spec, to_density=0.65, hardening=tuple(map(tuple, TRUE))), packing=packing).run()
print("target run", tgt.summary.get("steps"), tgt.summary.get("contact_added_mass_final"), time.process_time() - t0, flush=True)
ta = np.interp(rd, tgt.macro["relative_density"], tgt.macro["Sigma_a"])
target = TargetCurve(rd, ta)
fw.prepare(target)
norm = target.normalisers(ta)
base = None
out = {}
for label, fac in [("true", None), ("r3x(1+1e-6)", 1e-6), ("r3x(1+1e-3)", 1e-3), ("r3x1.05", 0.05)]:
    t = TRUE.copy()
    if fac is not None:
        t[3:, 1] *= 1 + fac  # x3 += log(1+fac): rows 3 and 4 move together
    t0 = time.process_time()
    run = fw([t])[0]
    f = run.at(rd)
    r = (f - ta) / norm
    line = f"{label:14s} rms vs target {np.sqrt(np.mean(r**2)):.3%} max {np.abs(r).max():.3%} (at rd {rd[np.argmax(np.abs(r))]:.3f})"
    if base is None:
        base = f
    else:
        d = (f - base) / norm
        line += f"  change vs true: rms {np.sqrt(np.mean(d**2)):.3e} max {np.abs(d).max():.3e}  dr/dx {np.sqrt(np.mean(d**2))/np.log1p(fac):.3g}"
    print(line, f"cpu {time.process_time()-t0:.0f}s", flush=True)
    out[label] = {"f": f.tolist()}
print("residual of true table:", np.round((base - ta) / norm * 100, 2).tolist())
json.dump({"rd": rd.tolist(), "target": ta.tolist(), **out}, open(f"docs/logs/hard_2026-12-15/probe_noise_{sys.argv[1]}.json", "w"))
