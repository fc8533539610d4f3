#!/usr/bin/env bash
# The first job of every GPU window: the CUDA tests, then the benchmarks the GPU figures come
# from, each step's output landing in RESULTS as it is written (a machine taken back mid-way
# still leaves what finished). Run from the repository root on the device machine, with Warp,
# Newton and cma on PYTHONPATH (the bundle: docs/gpu-session.md):
#
#   setsid nohup bash scripts/gpu/check.sh /root/check > /root/check.out 2>&1 < /dev/null &
#   sleep 540; cp /root/check/* $OUT/            # then poll: until [ -e /root/check/DONE ] ...
#
# Steps (STEPS, default "tests bench-generation bench-sim tests-slow"):
#   tests             pytest -m "cuda and not slow"  -> tests.log
#   bench-generation  eco bench generation --config configs/paper/upright-moe.yaml --device cuda
#                     (the shipped 64^3 VAE decoding, 10 s episodes, no overrides) -> generation.log
#   bench-sim         eco bench sim --device cuda --robots 64 --grid 64 --seconds 1 --profile -> sim.log
#   tests-slow        pytest -m "cuda and slow" (every paper config for two generations) -> tests-slow.log
#   census            (not in the default) eco bench census at 32^3 and 64^3, 500 designs x 10 s -> census.log
# Files in RESULTS (at most 8 come back from a device call): check.log (the timeline), the
# logs above, DONE. The last line of each benchmark log is its JSON record.
set -u
results=${1:?results folder}
mkdir -p "$results"
steps=${STEPS:-tests bench-generation bench-sim tests-slow}
python=${PYTHON:-python3}
log="$results/check.log"
say() { echo "[$(date -u +%H:%M:%S)] $*" | tee -a "$log"; }
export PYTHONUNBUFFERED=1
say "$(nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | head -1); $(nproc) cores"
say "$($python -c 'import torch, warp, newton; print("torch", torch.__version__, "warp", warp.__version__, "newton", newton.__version__)' 2>&1 | tail -1)"
say "commit $(git rev-parse --short HEAD 2>/dev/null || echo unknown)$(git diff --quiet 2>/dev/null || echo ' (modified)')"
for step in $steps; do
  say "step $step"
  case "$step" in
    tests)
      timeout "${TESTS_TIMEOUT:-900}" $python -m pytest -m "cuda and not slow" -q -rs tests > "$results/tests.log" 2>&1 ;;
    tests-slow)
      timeout "${SLOW_TIMEOUT:-1200}" $python -m pytest -m "cuda and slow" -q -rs tests > "$results/tests-slow.log" 2>&1 ;;
    bench-generation)
      timeout "${GENERATION_TIMEOUT:-900}" $python -m eco.cli bench generation --config configs/paper/upright-moe.yaml \
        --device cuda ${GENERATION_ARGS:-} > "$results/generation.log" 2>&1 ;;
    bench-sim)
      timeout "${SIM_TIMEOUT:-600}" $python -m eco.cli bench sim --device cuda --robots 64 --grid 64 --seconds 1 \
        --profile --stacks ours > "$results/sim.log" 2>&1 ;;
    census)
      for grid in 32 64; do
        timeout "${CENSUS_TIMEOUT:-900}" $python -m eco.cli bench census --grid $grid --designs 500 --seconds 10 \
          --batch 100 --device cuda >> "$results/census.log" 2>&1
      done ;;
    *)
      say "unknown step $step (tests, bench-generation, bench-sim, tests-slow, census)"; continue ;;
  esac
  status=$?
  say "step $step exited $status"
done
say "done"
touch "$results/DONE"
