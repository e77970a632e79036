#!/bin/bash
# Fresh-clone CI, then the idle-machine measurement of main after the session-8 merges; the
# 10,000-particle run is paused (SIGSTOP) meanwhile.
set -u
OUT=/work/s8/idle_$(date +%H%M); mkdir -p $OUT
BIG=$(pgrep -f "mpfem.cli compact --resume big10k" | tail -1)
[ -n "$BIG" ] && kill -STOP $BIG
rm -rf /tmp/ci && git clone -q /work/main /tmp/ci && cd /tmp/ci && (time CI=true bash .ci/run) > $OUT/ci.txt 2>&1; echo "ci rc $?" >> $OUT/ci.txt
cd /work/main && pip install -q -e ".[test]" > /dev/null 2>&1
export PYTHONPATH=/work/main/src
git log --oneline -1 > $OUT/commit.txt; uptime > $OUT/uptime_start.txt
NUMBA_NUM_THREADS=2 python -m mpfem.cli compact --quiet --json --out $OUT/warm > /dev/null 2>&1   # compile
for i in 1 2 3; do NUMBA_NUM_THREADS=2 python -m mpfem.cli compact --quiet --json --out $OUT/def2_$i > $OUT/def2_$i.json 2>$OUT/def2_$i.log; done
NUMBA_NUM_THREADS=1 python -m mpfem.cli compact --quiet --json --out $OUT/def1 > $OUT/def1.json 2>$OUT/def1.log
NUMBA_NUM_THREADS=1 python benchmarks/bench_hot.py --profile --threads 1 --json > $OUT/hot_profile1.json 2>$OUT/hot_profile1.log
NUMBA_NUM_THREADS=2 python benchmarks/bench_hot.py --profile --threads 2 --json > $OUT/hot_profile2.json 2>$OUT/hot_profile2.log
uptime > $OUT/uptime_mid.txt
NUMBA_NUM_THREADS=2 python -m mpfem.cli bench --scale --sizes 216 --threads 2 --json --out $OUT/scale216 > $OUT/scale216.json 2> $OUT/scale216.log
NUMBA_NUM_THREADS=2 /usr/bin/time -v python -m mpfem.cli bench --scale --sizes 1000 --threads 2 --json --out $OUT/scale1000 > $OUT/scale1000.json 2> $OUT/scale1000.log
uptime > $OUT/uptime_end.txt
[ -n "$BIG" ] && kill -CONT $BIG
echo done > $OUT/DONE
