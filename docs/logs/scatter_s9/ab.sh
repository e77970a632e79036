#!/bin/bash
# alternate old (5740e9f export) and new (worktree) bench_narrow runs; one thread
cd /work/wt-scatter
export NUMBA_NUM_THREADS=${THREADS:-1}
for r in 1 2 3; do
  for v in old new; do
    if [ $v = old ]; then src=/tmp/scatter_base/src; else src=/work/wt-scatter/src; fi
    PYTHONPATH=$src python benchmarks/bench_narrow.py --particles 216 --from-step 4000 --steps 300 --replay 20 --threads ${THREADS:-1} --json > /tmp/scatter_ab_${THREADS:-1}_${v}_$r.json 2>/tmp/scatter_ab_err_$v_$r.txt
    python - $v $r <<'PY'
import json,sys
s=open(f"/tmp/scatter_ab_{__import__('os').environ.get('THREADS','1')}_{sys.argv[1]}_{sys.argv[2]}.json").read()
d=json.loads(s)
sc=d["scatter"]
print(sys.argv[1], sys.argv[2], "scatter late ns/slot %.1f all %.1f replay med %.1f best %.1f | narrow late ns/visit %.0f | x %s near %s | load %.2f" % (
 sc["late"]["cpu_ns_per_slot"], sc["all"]["cpu_ns_per_slot"], sc["replay"]["cpu_ns_per_slot_median"], sc["replay"]["cpu_ns_per_slot_best"],
 d["late"]["cpu_ns_per_visit"], d["x_sha1"][:10], d["p_near_sha1"][:10], d["loadavg"][0]), flush=True)
PY
  done
done
