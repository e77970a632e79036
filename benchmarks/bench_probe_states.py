"""The states a moduli probe of one sphere lands in (session 9): issue 14's probe match
(tests/compaction/test_moduli.py ``_sphere_probe``: one elastic sphere R 0.5 in the simple-cubic
cell, mesh 0.15 mm, iso pre-strain 8 %, probe strain 1e-3, the shipped penalties) run at several
loading times, in the wall and the periodic cell, with and without contact-aware selective mass
scaling, at a given friction. Prints one row per run: the bulk response (sum of the 3x3 normal
block, MPa), the mean diagonal and off-diagonal, the probe's asymmetry and relaxation, the steps
and the contact mass added.

    python benchmarks/bench_probe_states.py [--cells walls,periodic] [--durations 2.8e-3,3e-3,3.3e-3]
        [--selective both] [--friction 0.0] [--json]

Why: the frictionless sphere spins during the loading (its contacts with the walls, which are
symmetry planes, and with its own image carry no shear), and the probe of a faceted sphere reads
one of a few discrete values according to where it stopped; a single run at one loading time
is one sample of them. With friction the periodic sphere stops spinning (the walls stay
frictionless: a symmetry plane carries no shear).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from _common import report

#: The probe of test_moduli's _sphere_probe: pre-strain, its loading time (the test's), probe strain.
ISO_STRAIN = 0.08
TEST_DURATION = 3e-3
PROBE_STRAIN = 1e-3


def probe(cell: str, duration: float, selective: bool, friction: float) -> dict:
    from mpfem.compaction import CompactionSpec, CompactionTest
    from mpfem.mesh.lattice import lattice_packing

    spec = CompactionSpec(cell=cell, steps=[{"path": "iso", "to_strain": ISO_STRAIN, "duration": duration},
                                            {"probe": "moduli", "probe_strain": PROBE_STRAIN}],
                          model="elastic", friction=friction, history_every=100, contact_mass_scaling=selective,
                          threads=1)
    start = time.process_time()
    result = CompactionTest(spec, packing=lattice_packing("sc", 1, 0.5, 1.0, 0.15)).run()
    m = result.summary["moduli"]
    C = np.array(m["C"])[:3, :3]
    return {"cell": cell, "duration_s": duration, "selective": selective, "friction": friction,
            "bulk_MPa": float(C.sum()), "C11_mean_MPa": float(np.diag(C).mean()),
            "C12_mean_MPa": float(C[~np.eye(3, dtype=bool)].mean()), "asymmetry": m["asymmetry"],
            "relaxation": m["relaxation"], "steps": result.summary["steps"],
            "contact_added_mass_max": result.summary.get("contact_added_mass_max"),
            "cpu_s": time.process_time() - start}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cells", default="walls,periodic")
    ap.add_argument("--durations", default=f"2.8e-3,{TEST_DURATION:g},3.3e-3", help="iso loading times, s")
    ap.add_argument("--selective", choices=("on", "off", "both"), default="both")
    ap.add_argument("--friction", type=float, default=0.0)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    modes = {"on": [True], "off": [False], "both": [True, False]}[args.selective]
    rows = []
    for cell in args.cells.split(","):
        for duration in map(float, args.durations.split(",")):
            for selective in modes:
                row = probe(cell, duration, selective, args.friction)
                rows.append(row)
                if not args.json:
                    print(f"{cell:9s} T {1e3 * duration:.2f} ms selective {'on ' if selective else 'off'} "
                          f"bulk {row['bulk_MPa']:8.2f} C11 {row['C11_mean_MPa']:7.2f} C12 {row['C12_mean_MPa']:6.2f} "
                          f"asymmetry {100 * row['asymmetry']:5.2f} % relaxation {row['relaxation']:.1e} "
                          f"steps {row['steps']}", flush=True)
    report(f"probe_states_f{args.friction:g}", {"rows": rows}, as_json=args.json)


if __name__ == "__main__":
    main()
