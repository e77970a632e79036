"""Residual of the TRUE table through the forward model against the test's target (the slow
five-row round trip of tests/compaction/test_hardening.py), for selective scaling on/off and a
run end 0.005 / 0 / 0.02 in density past the target's last point (0.005: the forward model
before 2026-12-15; 0: now).
Run: PYTHONPATH=src NUMBA_NUM_THREADS=1 python docs/logs/hard_2026-12-15/probe_margin.py"""
import math
from dataclasses import replace
import numpy as np
import mpfem.compaction.hardening as H
from mpfem.compaction import CompactionSpec, CompactionTest
from mpfem.mesh.packing import mesh_packing, random_packing

TRUE = ((0.0, 30.0), (0.05, 40.0), (0.15, 55.0), (0.3, 70.0), (0.6, 85.0))
packing, _ = mesh_packing(random_packing(8, seed=1, radius=0.3), size=0.2)
for cms in (None, False):
    spec = CompactionSpec(path="closed-die", contact_mass_scaling=cms)
    fw0 = H.CompactionForward(spec, packing=packing, workers=1)
    rd = np.linspace(fw0.rd0 + 0.03, 0.65, 30)
    tgt = CompactionTest(replace(spec, to_density=0.65, hardening=TRUE), packing=packing).run()
    m = tgt.macro
    print("cms", cms, "target: steps", tgt.summary["steps"], "last rows rd", np.round(m["relative_density"][-3:], 6),
          "added", tgt.summary.get("contact_added_mass_final"), "keie", tgt.summary.get("max_ke_ie_ratio"), flush=True)
    ta = np.interp(rd, m["relative_density"], m["Sigma_a"])
    target = H.TargetCurve(rd, ta)
    norm = target.normalisers(ta)
    for margin in (0.005, 0.0, 0.02):
        fw = H.CompactionForward(spec, packing=packing, workers=1)
        fw.prepare(target)  # ends at rd[-1]; closed die: axial strain = ln(V/V0) (volume exponent 1)
        fw.spec = replace(fw.spec, to_strain=math.log((rd[-1] + margin) / fw.rd0))
        run = fw([np.array(TRUE)])[0]
        r = (run.at(rd) - ta) / norm
        print(f"  margin {margin}: true-table misfit rms {np.sqrt(np.mean(r**2)):.3%} max {np.abs(r).max():.3%} "
              f"at rd {rd[np.argmax(np.abs(r))]:.3f}; run ends at rd {run.relative_density[-1]:.5f}", flush=True)
