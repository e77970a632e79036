#!/bin/bash
# Fresh-clone CI, then the idle-machine measurement of main after the session-9 merges beside the
# session-8 final main 5740e9f (detached /work/wt-acc9) in the same window; the 10,000-particle
# run is paused (SIGSTOP) meanwhile.
set -u
OUT=/work/s9/idle/out_$(date +%H%M); mkdir -p $OUT
BIG=$(pgrep -f "mpfem.cli compact --resume big10k" | tail -1)
[ -n "$BIG" ] && kill -STOP $BIG
rm -rf /tmp/ci && git clone -q /work/main /tmp/ci && cd /tmp/ci && (time CI=true bash .ci/run) > $OUT/ci.txt 2>&1; echo "ci rc $?" >> $OUT/ci.txt
cd /work/main && pip install -q -e ".[test]" > /dev/null 2>&1
git log --oneline -1 > $OUT/commit.txt; uptime > $OUT/uptime_start.txt
mkdir -p /work/wt-acc9/benchmarks/results && cp -rn /work/main/benchmarks/results/packings /work/wt-acc9/benchmarks/results/
for REV in base main; do
  if [ $REV = base ]; then cd /work/wt-acc9; else cd /work/main; fi
  export PYTHONPATH=$PWD/src
  NUMBA_NUM_THREADS=2 python -m mpfem.cli bench --quick --only elements --json --out /tmp/eb_$REV > $OUT/bench_elements_$REV.json 2>/dev/null
  NUMBA_NUM_THREADS=2 python -m mpfem.cli compact --quiet --json --out $OUT/warm_$REV > /dev/null 2>&1   # compile
  for i in 1 2 3; do NUMBA_NUM_THREADS=2 python -m mpfem.cli compact --quiet --json --out $OUT/def2_${REV}_$i > $OUT/def2_${REV}_$i.json 2>$OUT/def2_${REV}_$i.log; done
  NUMBA_NUM_THREADS=1 python -m mpfem.cli compact --quiet --json --out $OUT/def1_$REV > $OUT/def1_$REV.json 2>$OUT/def1_$REV.log
  NUMBA_NUM_THREADS=1 python benchmarks/bench_hot.py --profile --threads 1 --json > $OUT/hot_profile1_$REV.json 2>$OUT/hot_profile1_$REV.log
  NUMBA_NUM_THREADS=2 python -m mpfem.cli bench --scale --sizes 216 --threads 2 --json --out $OUT/scale216_$REV > $OUT/scale216_$REV.json 2> $OUT/scale216_$REV.log
done
cd /work/main; export PYTHONPATH=/work/main/src
NUMBA_NUM_THREADS=2 python benchmarks/bench_hot.py --profile --threads 2 --json > $OUT/hot_profile2_main.json 2>$OUT/hot_profile2_main.log
uptime > $OUT/uptime_mid.txt
NUMBA_NUM_THREADS=2 /usr/bin/time -v python -m mpfem.cli bench --scale --sizes 1000 --threads 2 --json --out $OUT/scale1000 > $OUT/scale1000.json 2> $OUT/scale1000.log
uptime > $OUT/uptime_end.txt
[ -n "$BIG" ] && kill -CONT $BIG
echo done > $OUT/DONE
