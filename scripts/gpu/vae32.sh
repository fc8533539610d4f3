#!/usr/bin/env bash
# Train the 32^3 VAE on one H100 and export it, ready to ship as eco/assets/vae/grid32.pt.
#
# Expected run time: MINUTES of training (default 18) + about 3 minutes (35 s of throughput
# benchmarks, ~30 s of start-up: held-out and latent-stats designs, ~60 s of final export and
# evaluation on 1000 held-out designs, plus the export's STATS latent-stats designs: about 20 s
# to generate 20000 with 12 workers at their measured ~1000 valid designs/s). The default does NOT fit one 10-minute device call: run it
# detached and poll (below), or in the foreground with MINUTES=6.
#
# Recipe (configs/vae/grid32-grow.yaml says why): the shipped 16^3 model grown by one level
# (--grow eco/assets/vae/grid16.pt), valid designs only, bf16 autocast, batch ~256, every fresh
# design reused R times on average in random cube symmetries. R is fitted from two measurements
# taken at the start, on this machine, in parallel: the model step (eco.genome.bench, contiguous
# and channels-last 3D; the faster layout is used) and the valid-design stream of W data workers
# (eco.genome.bench --data-only); R = round(0.9 * model rate / data rate), 1..RMAX (16). Both go
# to bench.json. DRY=1 uses R=2 whatever the CPU measured, so that the reuse pool runs. The
# learning-rate schedule is fitted to MINUTES (--fit-steps).
#
# Files, all in DIR (default $OUT), at most 6, each <= 16 MiB, written as they appear so that a
# cut-off call still returns the latest model:
#   vae32.log       everything printed (benchmarks, training, export)
#   bench.json      model-step designs/s per layout, data-stream designs/s, chosen R and layout
#   metrics.jsonl   the training log rows and held-out (256) evaluations, copied every 20 s
#   vae32.pt        fp16 weights (an export, ~8.5 MB), rewritten at every checkpoint (500 steps);
#                   at the end the final export (latent stats re-measured, as the 16^3 model's)
#   vae32.json      the sidecar: metrics on COUNT (1000) held-out designs, commands, lineage
#                   (the 16^3 model's five stages, then this one): ready to ship
#   DONE            written last
# The full training checkpoint (with the optimizer, ~45 MB) stays in RUN (default /tmp/vae32run-<digest
# of the command's start, seed, lr, batch, R, CL and SET>: the same command on the same machine
# resumes its own run, any other starts a new one; the trainer refuses to resume a run under other
# settings, and then nothing is exported).
#
# Usage, from the repo root on the GPU machine (torch with CUDA; no bundle needed):
#   one call, foreground:  MINUTES=6 bash scripts/gpu/vae32.sh
#   20 minutes, detached:  call 1: setsid nohup bash scripts/gpu/vae32.sh /tmp/v32 > /tmp/v32.out 2>&1 < /dev/null &
#                                  sleep 540; cp /tmp/v32/* $OUT/
#                          call 2: sleep 540; cp /tmp/v32/* $OUT/      call 3: until [ -e /tmp/v32/DONE ]; do sleep 10; done; cp /tmp/v32/* $OUT/
#   same machine, continue a stopped run:   the same command again (its RUN digest is the same)
#   later window, continue an export:       INIT=path/vae32.pt LINEAGE=path/vae32.json SEED=11 LR=2e-4 bash scripts/gpu/vae32.sh
#     (fresh optimizer and schedule from the exported weights, new seed so that it sees new designs;
#      carry the two files in the job's tree)
# Environment: MINUTES (18), W data workers (4), BATCH (256), R and CL (fitted when unset; CL is
# true/false for channels-last), COMPILE (false; true: train.compile, 1.28x the model step on an H100
# after ~35 s more start-up, and the start-up benchmarks time the compiled step), RMAX (16),
# SEED (7), LR (5e-4), COUNT (1000), STATS (20000: designs of the export's latent stats), RUN (see above),
# PYTHON (python3), SET (more overrides, e.g. SET="train.beta=0.04"); NAME, CONFIG, GROW,
# GROW_LINEAGE (set by vae64.sh). DRY=1 runs it all on the
# CPU in 10-25 minutes with tiny sizes (most of it compiling the noise an untrained model decodes; checks paths,
# overrides, export and evaluation; its numbers mean nothing).
set -u
dir=${1:-${OUT:?give an output folder or set OUT}}
mkdir -p "$dir"
rm -f "$dir/DONE"
py=${PYTHON:-python3}
# scripts/gpu/vae64.sh runs this script with NAME=vae64, CONFIG, GROW and GROW_LINEAGE of 64^3
name=${NAME:-vae32}
config=${CONFIG:-configs/vae/grid32-grow.yaml}
grow=${GROW:-eco/assets/vae/grid16.pt}
grow_lineage=${GROW_LINEAGE:-${grow%.pt}.json}
minutes=${MINUTES:-18}
workers=${W:-4}
batch=${BATCH:-256}
seed=${SEED:-7}
lr=${LR:-5e-4}
count=${COUNT:-1000}
# designs the export measures the latent stats on (docs/benchmarks.md "Latent stats from more designs")
stats=${STATS:-20000}
compile=${COMPILE:-false}
dev=cuda
# the run folder of this very command: 2026-12-24, a second command on a warm machine with another
# seed and loss weight found the first command's finished run in the one default folder, resumed
# it, took no step and re-exported its model
run=${RUN:-/tmp/${name}run-$(echo "$config ${INIT:-$grow} $seed $lr $batch ${R:-} ${CL:-} ${SET:-} ${DRY:-0}" | md5sum | cut -c1-8)}
export PYTHONUNBUFFERED=1
log="$dir/$name.log"
say() { echo "$(date -u +%T) $*" | tee -a "$log"; }
tiny=""
if [ "${DRY:-0}" = 1 ]; then
  # an untrained model decodes noise, which takes the compiler ~1 min a design on a CPU: evaluate on 1-2
  dev=cpu; minutes=${MINUTES:-2}; batch=${BATCH:-8}; workers=${W:-1}; count=${COUNT:-2}; stats=${STATS:-32}
  tiny="train.eval_count=1 train.stats_count=16 train.pool_size=64 train.eval_every=1000 train.checkpoint_every=2 train.warmup_steps=1 train.steps=6"
fi
say "$name: config=$config dir=$dir run=$run minutes=$minutes workers=$workers batch=$batch seed=$seed lr=$lr compile=$compile dev=$dev"
{ nvidia-smi -L 2>/dev/null || echo "no nvidia-smi"; $py -c "import torch, sys; print(sys.version.split()[0], 'torch', torch.__version__, 'cuda', torch.cuda.is_available())"; nproc; } 2>&1 | tee -a "$log"

# 1. throughput: the model step per memory layout (sequential, on the GPU) while the data stream
# is timed (W worker processes); both ~30 s
if [ -z "${R:-}" ] || [ -z "${CL:-}" ]; then
  secs=20; msecs=6; mbatch=$batch
  if [ "$dev" = cpu ]; then secs=3; msecs=1; mbatch=2; fi
  $py -m eco.genome.bench --config $config --data-only --workers "$workers" --seconds $secs > /tmp/$name-bench-data.json 2>>"$log" &
  data_pid=$!
  for cl in false true; do
    $py -m eco.genome.bench --config $config --device $dev --seconds $msecs --set train.batch_size=$mbatch train.reuse=1 train.channels_last=$cl train.compile=$compile \
      > /tmp/$name-bench-cl-$cl.json 2>>"$log" || echo '{"model_designs_per_s": 0}' > /tmp/$name-bench-cl-$cl.json
  done
  wait $data_pid || echo '{"stream_designs_per_s": 0}' > /tmp/$name-bench-data.json
  choice=$($py - "$batch" "${R:-}" "${CL:-}" "$name" "${RMAX:-16}" <<'EOF'
import json, sys
batch, r_set, cl_set, name, rmax = int(sys.argv[1]), sys.argv[2], sys.argv[3], sys.argv[4], int(sys.argv[5])
data = json.load(open(f"/tmp/{name}-bench-data.json"))
model = {cl: json.load(open(f"/tmp/{name}-bench-cl-{cl}.json")) for cl in ("false", "true")}
cl = cl_set or max(model, key=lambda k: model[k].get("model_designs_per_s", 0))
m, d = model[cl].get("model_designs_per_s", 0), data.get("stream_designs_per_s", 0)
r = int(r_set) if r_set else (max(1, min(rmax, round(0.9 * m / d))) if d > 0 and m > 0 else 4)
b = r * max(1, round(batch / r))
json.dump({"model": model, "data": data, "channels_last": cl, "reuse": r, "batch_size": b,
           "model_over_data": m / d if d else None}, open(f"/tmp/{name}-bench.json", "w"), indent=1)
print(cl, r, b)
EOF
)
  cp /tmp/$name-bench.json "$dir/bench.json"
  batch0=$batch
  read -r CL R batch <<< "$choice"
  if [ -z "${batch:-}" ]; then say "bench: no choice could be made (see above); using R=4, contiguous"; CL=false; R=4; batch=$(( 4 * ((batch0 + 2) / 4) )); fi
  say "bench: $(tr -d '\n' < "$dir/bench.json" | tr -s ' ')"
else
  batch=$(( R * ((batch + R / 2) / R) ))
fi
if [ "$dev" = cpu ] && [ "${DRY:-0}" = 1 ]; then R=2; batch=$(( 2 * ((batch + 1) / 2) )); fi
say "chosen: channels_last=$CL reuse=$R batch=$batch (fresh designs per step $((batch / R)))"

# 2. train: grow the shipped 16^3 model (or continue INIT), to MINUTES, exporting at every checkpoint
if [ -n "${INIT:-}" ]; then start="--init $INIT"; lineage=${LINEAGE:-}; else start="--grow $grow"; lineage=${LINEAGE:-$grow_lineage}; fi
[ -e "${INIT:-$grow}" ] || { say "missing ${INIT:-$grow}: the model to start from (GROW or INIT)"; touch "$dir/DONE"; exit 1; }
fit="--fit-steps"; [ "$dev" = cpu ] && fit=""
cmd="$py -m eco.genome.train --config $config --device $dev --out $run --max-minutes $minutes $fit $start --resume --export $dir/$name.pt --set train.batch_size=$batch train.reuse=$R train.channels_last=$CL train.compile=$compile train.data_workers=$workers train.seed=$seed train.lr=$lr ${SET:-} $tiny"
say "train: $cmd"
started=$(mktemp); sleep 1  # the checkpoint must be newer than this to be this command's
( while sleep 20; do cp "$run/metrics.jsonl" "$dir/metrics.jsonl" 2>/dev/null; done ) &
copier=$!
$cmd 2>&1 | tee -a "$log"
trained=${PIPESTATUS[0]}
kill $copier 2>/dev/null
cp "$run/metrics.jsonl" "$dir/metrics.jsonl"
# a failed command exports nothing unless it wrote a checkpoint (a run cut off in its steps); a refused
# --resume (other settings) must not re-export the folder's old model as this command's
if [ ! -e "$run/checkpoint.pt" ] || { [ "$trained" != 0 ] && [ ! "$run/checkpoint.pt" -nt "$started" ]; }; then
  say "training failed (status $trained) before writing a checkpoint: nothing to export"; touch "$dir/DONE"; exit 1
fi
say "training status $trained"

# 3. export (latent stats re-measured with the fp16 weights on STATS designs, W processes generating
#    them) and evaluate on COUNT held-out designs
note="$(nvidia-smi --query-gpu=name --format=csv,noheader 2>/dev/null | head -1 || true), $(date -u +%F), scripts/gpu/$name.sh: $minutes min, $workers data workers, reuse $R, channels_last $CL, compile $compile"
[ "$dev" = cpu ] && note="CPU dry run of scripts/gpu/$name.sh, $(date -u +%F)"
say "export: $run/checkpoint.pt -> $dir/$name.pt"
$py -m eco.genome.export "$run/checkpoint.pt" "$dir/$name.pt" --device $dev --count "$count" --remeasure-latent \
  --stats-count "$stats" --workers "$workers" ${lineage:+--lineage "$lineage"} --train-command "$cmd" --note "$note" 2>&1 |
  while IFS= read -r line; do echo "$(date -u +%T) $line"; done >> "$log"  # as it comes, so that a cut-off call shows how far it got
status=${PIPESTATUS[0]}
$py - "$dir/$name.json" <<'EOF' 2>&1 | tee -a "$log"
import json, sys
m = json.load(open(sys.argv[1]))["metrics"]
print("final:", {k: round(m[k], 4) if isinstance(m[k], float) else m[k] for k in
      ("occupied_iou", "bone_iou", "valid_fraction_random", "valid_fraction_reconstructed", "step", "meets_quality_bar")})
EOF
say "export status $status; done"
touch "$dir/DONE"
