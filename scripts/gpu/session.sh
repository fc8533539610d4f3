#!/usr/bin/env bash
# One GPU session in three calls, each under 10 minutes (the machine goes back after 30 s idle, so
# call them back to back). Run from the repository root on the device machine, bundle unpacked in
# /tmp/site (docs/gpu-session.md says how), PYTHONPATH=/tmp/site:$PWD:
#
#   call 2: bash scripts/gpu/session.sh start  $OUT   copy the tree to /root/eco, start the reduced
#                                                     sweep detached on the CPU cores (reproduction_sweep.sh),
#                                                     then the three demo experts (pretrain_demo_experts.sh)
#   call 3: BUDGET=360 bash scripts/gpu/session.sh bench $OUT   every speed measurement
#                                                     (bench.sh, then determinism.sh)
#   any:    bash scripts/gpu/session.sh collect $OUT  collect the finished sweep trials only
#
# Environment: WORKERS (sweep trials at once, default 13), BUDGET (bench18's, default 360 s).
# Files back, at most 8 per call: bench18.tar.gz (bench18's and determinism18's files) or demo22.tar.gz
# (pretrain22's 4 files), repro16-compact.tar.gz, repro16-status.json, repro16-sweep.log, session.log.
set -u
stage=${1:?start, bench or collect}
out=${2:?output folder}
mkdir -p "$out"
log="$out/session.log"
say() { echo "[$(date -u +%H:%M:%S)] $*" | tee -a "$log"; }
export PYTHONUNBUFFERED=1
collect() {
  [ -d /root/repro/repro-16 ] || { say "no sweep to collect"; return; }
  (cd /root/eco && bash scripts/gpu/reproduction_sweep.sh --collect /root/repro "$out") 2>&1 | tee -a "$log"
}
case "$stage" in
  start)
    say "$(nvidia-smi --query-gpu=name --format=csv,noheader | head -1); $(nproc) cores"
    rm -rf /root/eco && mkdir -p /root/eco && tar c --exclude=./.gpubundle --exclude=./runs . | tar x -C /root/eco
    (cd /root/eco && WORKERS=${WORKERS:-13} setsid nohup bash scripts/gpu/reproduction_sweep.sh /root/repro \
      > /root/repro.log 2>&1 < /dev/null &)
    say "sweep started detached (WORKERS=${WORKERS:-13}); pretrain22 next"
    OUT=/root/p22 PYTHON=python3 timeout 520 bash scripts/gpu/pretrain_demo_experts.sh > /root/p22.out 2>&1
    say "pretrain22 exited $?"
    tar czf "$out/demo22.tar.gz" -C /root p22 p22.out
    tail -30 /root/p22/pretrain22.log 2>/dev/null | tee -a "$log"
    collect
    ;;
  bench)
    OUT=/root/b18 BUDGET=${BUDGET:-360} PYTHON=python3 timeout $((${BUDGET:-360} + 40)) bash scripts/gpu/bench.sh > /root/b18.out 2>&1
    say "bench18 exited $?"
    OUT=/root/d18 timeout 150 bash scripts/gpu/determinism.sh > /root/d18.out 2>&1
    say "determinism18 exited $?"
    tar czf "$out/bench18.tar.gz" -C /root b18 b18.out d18 d18.out
    tail -40 /root/b18/bench18.log 2>/dev/null | tee -a "$log"
    collect
    ;;
  collect)
    collect
    ;;
  *)
    echo "session.sh: unknown stage $stage (start, bench or collect)" >&2
    exit 2
    ;;
esac
