#!/usr/bin/env bash
# The reduced-scale reproduction sweep (configs/sweeps/repro-16.yaml) on the CPU cores of
# a GPU machine, detached so that it runs on across calls while the machine stays warm:
#
#   setsid nohup bash scripts/gpu/reproduction_sweep.sh /root/repro > /root/repro.log 2>&1 &
#
# WORKERS trials at once (default 11 of the 16 cores: the rest are left to the GPU jobs of the same
# calls), in ORDER (default conditions: every seed of the first condition, then the next, so that a
# cut-off sweep settles the first claims; seeds: the first seed of every condition first). A tiny run first compiles Warp's CPU kernels once, so the workers do not all compile them
# at the same time. Trials already finished in the committed compact copy (docs/reproduction/repro-16)
# are skipped. Any later call collects what has finished:
#
#   bash scripts/gpu/reproduction_sweep.sh --collect /root/repro $OUT
#
# which writes $OUT/repro16-compact.tar.gz (the compact copy of the finished trials, the
# docs/reproduction/repro-16 layout), $OUT/repro16-status.json and $OUT/repro16-sweep.log.
set -uo pipefail
if [ "${1:-}" = "--collect" ]; then
  dir=$2; out=$3
  rm -rf "$dir/compact" && mkdir -p "$out"
  python3 -m eco.cli analysis compact "$dir/repro-16" --out "$dir/compact" --finished-only
  tar czf "$out/repro16-compact.tar.gz" -C "$dir/compact" .
  cp "$dir/repro-16/status.json" "$out/repro16-status.json" 2>/dev/null
  tail -c 200000 "$dir/sweep.log" > "$out/repro16-sweep.log" 2>/dev/null
  python3 - "$dir/repro-16/status.json" <<'PY'
import json, sys, collections
rows = json.load(open(sys.argv[1]))["trials"]
print("trials:", dict(collections.Counter(r["state"] for r in rows)))
for r in rows:
    if r["state"] in ("running", "resumed", "failed"):
        print(f'  {r["condition"]}/seed-{r["seed"]}: {r["state"]} gen {r["generation"]}/{r["generations"]} {r.get("note", "")}')
PY
  exit 0
fi
dir=${1:-/root/repro}
workers=${WORKERS:-11}
order=${ORDER:-conditions}  # conditions: all seeds of flat, then upright, ... (claims in order)
sweep=${SWEEP:-configs/sweeps/repro-16.yaml}
base=${BASE:-configs/repro/base16.yaml}
skip=()
[ -d docs/reproduction/repro-16 ] && skip=(--skip-finished-in docs/reproduction/repro-16)
mkdir -p "$dir"
echo "$(date -u +%FT%TZ) warm-up: compiling Warp's CPU kernels"
python3 -m eco.run --config "$base" --out "$dir/warmup" --device cpu generations=1 episode_seconds=0.5 \
  > "$dir/warmup.log" 2>&1 || { echo "warm-up failed:"; tail -20 "$dir/warmup.log"; }
echo "$(date -u +%FT%TZ) sweep: $workers workers"
python3 -m eco.sweep "$sweep" --out "$dir/repro-16" --workers "$workers" --order "$order" --device cpu "${skip[@]}" > "$dir/sweep.log" 2>&1
echo "$(date -u +%FT%TZ) sweep exited with $?"
touch "$dir/DONE"
