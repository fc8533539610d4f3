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
#   bench-sim-fused   (not in the default) bench-sim with --rigid-solver fused (SimConfig.rigid_solver: eco's
#                     one-launch Featherstone step instead of Newton's) -> fused.log
#   tests-slow        pytest -m "cuda and slow" (every paper config for two generations) -> tests-slow.log
#   tests-fused       (not in the default) the fused Featherstone step's CUDA tests alone -> tests-fused.log
#   tests-graphs      (not in the default) the learner's CUDA-graph tests and the rollouts' sync check
#                     alone (tests/test_cuda.py -k "replayed or never_synchronise") -> tests-graphs.log
#   bench-sim-tiling  (not in the default) bench-sim (no profile) for each "chunk/group/threads" of
#                     TILINGS (SimConfig.wrench_chunk, wrench_group, wrench_threads; default below) of
#                     the bone-wrench reduction -> tiling.log
#   generation-bf16   (not in the default) bench-generation with the experts' and the critic's U-Nets in
#                     bfloat16 (policy.*.encoder.unet_dtype=bfloat16) -> generation-bf16.log
#   generation-eager  (not in the default) bench-generation with cuda_graphs=false: the learner's
#                     CUDA graphs' share of it -> generation-eager.log
#   bench-policy      (not in the default) eco bench policy: one PPO minibatch (128 robots) of the paper-4
#                     policy and critic with the 64^3 U-Net, float32 and bfloat16, with its 25 costliest
#                     kernels -> policy.log
#   generation-tuned  (not in the default) bench-generation with the fused Featherstone step
#                     (sim.rigid_solver=fused) and the fastest wrench tiling of tiling.log (run
#                     bench-sim-tiling first; the default tiling without it) -> generation-tuned.log;
#                     TUNED_ARGS adds overrides (e.g. the bfloat16 U-Nets)
#   census            (not in the default) eco bench census at CENSUS_GRIDS (default 16 32 64), 500 designs x 10 s -> census.log
#   bench-sim-generic (not in the default) ours vs Newton's generic stacks (particles + add_spring + bones on
#                     SolverSemiImplicit and SolverXPBD), 16 robots x 64^3, each stack at the largest stable
#                     dt its probe finds (--generic-probe) -> generic.log
#   determinism       (not in the default) scripts/gpu/determinism.py (the run config's `deterministic`
#                     option: repeat differences and cost of the controller's segment ops, 64 robots x
#                     5000 voxels) -> determinism.jsonl, then eco bench policy --deterministic -> determinism.log
#   mass-matrix       (not in the default) scripts/gpu/mass_matrix.py (the block mass-matrix products
#                     against Newton's dense ones on CUDA: bit equality, time, profile) -> mass_matrix.jsonl
#   share             (not in the default) SHARE_TRIALS (default "2 4") concurrent one-generation trials
#                     of configs/paper/upright-moe.yaml through eco sweep --device cuda --workers N,
#                     GPU memory sampled every second by nvidia-smi -> share.log, share-memory-N.csv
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
    tests-fused)
      timeout "${TESTS_TIMEOUT:-900}" $python -m pytest -m cuda -q -rs tests/test_fused_featherstone.py tests/test_fused_substep.py \
        > "$results/tests-fused.log" 2>&1 ;;
    tests-slow)
      timeout "${SLOW_TIMEOUT:-1200}" $python -m pytest -m "cuda and slow" -q -rs tests > "$results/tests-slow.log" 2>&1 ;;
    bench-generation)
      timeout "${GENERATION_TIMEOUT:-900}" $python -m eco.cli bench generation --config configs/paper/upright-moe.yaml \
        --device cuda ${GENERATION_ARGS:-} > "$results/generation.log" 2>&1 ;;
    bench-sim)
      timeout "${SIM_TIMEOUT:-600}" $python -m eco.cli bench sim --device cuda --robots 64 --grid 64 --seconds 1 \
        --profile --stacks ours > "$results/sim.log" 2>&1 ;;
    bench-sim-fused)
      timeout "${SIM_TIMEOUT:-600}" $python -m eco.cli bench sim --device cuda --robots 64 --grid 64 --seconds 1 \
        --profile --stacks ours --rigid-solver fused > "$results/fused.log" 2>&1 ;;
    tests-graphs)
      timeout "${TESTS_TIMEOUT:-900}" $python -m pytest -m cuda -q -rs tests/test_cuda.py -k "replayed or never_synchronise" \
        > "$results/tests-graphs.log" 2>&1 ;;
    bench-sim-tiling)
      for tiling in ${TILINGS:-64/32/1 256/16/64 512/16/128 1024/8/128 4096/4/256 65536/1/256}; do
        IFS=/ read -r chunk group threads <<< "$tiling"
        echo "tiling $tiling" >> "$results/tiling.log"
        timeout "${SIM_TIMEOUT:-600}" $python -m eco.cli bench sim --device cuda --robots 64 --grid 64 --seconds 1 \
          --stacks ours --wrench-chunk "$chunk" --wrench-group "$group" --wrench-threads "$threads" 2>&1 | tail -1 \
          >> "$results/tiling.log"
      done ;;
    generation-bf16)
      timeout "${GENERATION_TIMEOUT:-900}" $python -m eco.cli bench generation --config configs/paper/upright-moe.yaml \
        --device cuda policy.expert.encoder.unet_dtype=bfloat16 policy.critic.encoder.unet_dtype=bfloat16 \
        ${GENERATION_ARGS:-} > "$results/generation-bf16.log" 2>&1 ;;
    generation-eager)
      timeout "${GENERATION_TIMEOUT:-900}" $python -m eco.cli bench generation --config configs/paper/upright-moe.yaml \
        --device cuda cuda_graphs=false ${GENERATION_ARGS:-} > "$results/generation-eager.log" 2>&1 ;;
    share)
      for n in ${SHARE_TRIALS:-2 4}; do
        spec="$results/share-$n.yaml"
        printf 'description: %s concurrent paper trials of one generation\nbase: %s\nseeds: %s\nconditions:\n  paper:\n    description: configs/paper/upright-moe.yaml for one generation\n    overrides: {generations: 1}\n' \
          "$n" "$PWD/configs/paper/upright-moe.yaml" "$n" > "$spec"
        nvidia-smi --query-gpu=timestamp,memory.used,utilization.gpu --format=csv -l 1 > "$results/share-memory-$n.csv" 2>&1 &
        smi=$!
        start=$(date +%s)
        timeout "${SHARE_TIMEOUT:-900}" $python -m eco.cli sweep "$spec" --out "/tmp/eco-share-$n" --device cuda --workers "$n" \
          >> "$results/share.log" 2>&1
        echo "share $n trials: exit $? after $(( $(date +%s) - start )) s" >> "$results/share.log"
        kill $smi 2>/dev/null
        for t in /tmp/eco-share-$n/paper/seed-*/; do
          [ -f "$t/history.jsonl" ] && echo "$t $(tail -1 "$t/history.jsonl" | $python -c 'import json,sys; r=json.loads(sys.stdin.read()); print(json.dumps(r.get("seconds")))')" >> "$results/share.log"
        done
      done ;;
    generation-tuned)
      tuned=$($python - "$results/tiling.log" <<'PY'
import json, sys
best, tiling = None, None
try:
    lines = open(sys.argv[1]).read().splitlines()
except OSError:
    lines = []
for line in lines:
    if line.startswith("tiling "):
        tiling = line.split()[1]
    elif line.startswith("{") and tiling:
        rate = json.loads(line)["stacks"]["ours"]["node_substeps_per_s"]
        if best is None or rate > best[0]:
            best = (rate, tiling)
if best:
    chunk, group, threads = best[1].split("/")
    print(f"sim.wrench_chunk={chunk} sim.wrench_group={group} sim.wrench_threads={threads}")
PY
)
      say "generation-tuned: sim.rigid_solver=fused $tuned ${TUNED_ARGS:-}"
      timeout "${GENERATION_TIMEOUT:-900}" $python -m eco.cli bench generation --config configs/paper/upright-moe.yaml \
        --device cuda sim.rigid_solver=fused $tuned ${TUNED_ARGS:-} > "$results/generation-tuned.log" 2>&1 ;;
    bench-policy)
      timeout "${POLICY_TIMEOUT:-600}" $python -m eco.cli bench policy --device cuda --robots 128 --grid 64 --experts 4 \
        --pooling unet --unet-dtype float32,bfloat16 --repeats 3 --profile 25 > "$results/policy.log" 2>&1 ;;
    census)
      for grid in ${CENSUS_GRIDS:-16 32 64}; do
        timeout "${CENSUS_TIMEOUT:-900}" $python -m eco.cli bench census --grid $grid --designs 500 --seconds 10 \
          --batch 100 --device cuda >> "$results/census.log" 2>&1
      done ;;
    bench-sim-generic)
      timeout "${SIM_TIMEOUT:-600}" $python -m eco.cli bench sim --device cuda --robots 16 --grid 64 --seconds 0.2 \
        --generic-probe --stacks ours,generic,generic_xpbd > "$results/generic.log" 2>&1 ;;
    determinism)
      timeout 300 $python scripts/gpu/determinism.py --out "$results/determinism.jsonl" --device cuda --robots 64 \
        --voxels 5000 > "$results/determinism.log" 2>&1
      timeout 120 $python -m eco.cli bench policy --device cuda --robots 64 --voxels 5000 --deterministic \
        --experts 1,4 --repeats 10 >> "$results/determinism.log" 2>&1 ;;
    mass-matrix)
      timeout 600 $python scripts/gpu/mass_matrix.py --out "$results/mass_matrix.jsonl" > "$results/mass_matrix.log" 2>&1 ;;
    *)
      say "unknown step $step (tests, tests-fused, tests-graphs, bench-generation, generation-eager, generation-bf16, generation-tuned, bench-sim, bench-sim-fused, bench-sim-tiling, bench-sim-generic, bench-policy, tests-slow, census, share, determinism, mass-matrix)"; continue ;;
  esac
  status=$?
  say "step $step exited $status"
done
say "done"
touch "$results/DONE"
