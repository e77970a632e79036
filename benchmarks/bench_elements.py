"""Element kernels: ns per element per step (time per zone cycle), node gather and update included.

    python benchmarks/bench_elements.py [--tets 300000] [--threads 1 2] [--steps 20] [--repeats 7]
                                        [--kinds elastic_tet4 j2_tet4 j2_tet4_anp] [--json]

Reports the median over repetitions (wall clock), min and max, the median process CPU time
(one thread: independent of the machine's other load), the plastic fraction, the load average.
Target: J2 tet4-anp <= 100 ns on one thread; 2 threads >= 1.7x faster.
"""

from __future__ import annotations

import argparse

from _common import report


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tets", type=int, default=300_000)
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--kinds", nargs="+", default=["elastic_tet4", "j2_tet4", "j2_tet4_anp"])
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)

    from mpfem.perf.elements import build_box_model, element_benchmark

    out = {}
    for kind in args.kinds:
        md = build_box_model(kind, args.tets)
        for t in args.threads:
            r = element_benchmark(kind, args.tets, t, steps=args.steps, repeats=args.repeats, model_dt=md)
            out[f"{kind}_{t}"] = r
    anp = [out.get(f"j2_tet4_anp_{t}") for t in (1, 2)]
    if all(anp):
        out["j2_anp_speedup_2_threads"] = anp[0]["ns_per_element_step"] / anp[1]["ns_per_element_step"]
        out["targets"] = {"j2_anp_1_thread_ns": 100.0, "j2_anp_1_thread_over_target": anp[0]["ns_per_element_step"] / 100.0,
                          "j2_anp_1_thread_cpu_over_target": anp[0]["cpu_ns_per_element_step"] / 100.0,
                          "speedup_2_threads": 1.7}
    report("elements", out, args.json)


if __name__ == "__main__":
    main()
