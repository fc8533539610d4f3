#!/usr/bin/env bash
# Resume on CUDA: the run checkpoint (eco.statefile, no pickle) round-trips a CUDA run.
# Expected run time: 3-6 minutes on one H100 (two tiny smoke runs; warp compiles kernels once).
# Writes under "$OUT": log.txt (everything), result.json (one record per check).
# Checks: (1) a smoke run on cuda killed with SIGKILL right after generation 0's checkpoint
# resumes with exit status 0 and ends with generations [0, 1], status finished;
# (2) the checkpoint reads back with eco.statefile and holds CUDA RNG states;
# (3) a bit flip in the checkpoint is refused on resume (exit 2, "damaged").
set -u
OUT="${OUT:-/tmp/issue20-out}"
mkdir -p "$OUT"
LOG="$OUT/log.txt"
exec > >(tee -a "$LOG") 2>&1
PY="${PYTHON:-python}"
RUN="$OUT/run-killed"
rm -rf "$RUN"
echo "# $(date -u +%FT%TZ) start; $($PY -c 'import torch; print(torch.__version__, torch.cuda.get_device_name(0))')"
$PY -m eco.run --config configs/smoke.yaml --device cuda --out "$RUN" --seed 3 generations=2 &
PID=$!
for _ in $(seq 1 3000); do
  if [ -f "$RUN/checkpoints/last.pt" ]; then break; fi
  if ! kill -0 "$PID" 2>/dev/null; then break; fi
  sleep 0.1
done
kill -9 "$PID" 2>/dev/null; wait "$PID" 2>/dev/null
echo "# killed after generation 0's checkpoint"
$PY -m eco.run --resume "$RUN" --device cuda; RESUME_RC=$?
$PY - "$RUN" "$RESUME_RC" <<'PYEOF' > "$OUT/result.json"
import json, sys
from pathlib import Path
from eco import statefile
from eco.run.loop import CHECKPOINT_FORMAT
run, rc = Path(sys.argv[1]), int(sys.argv[2])
history = [json.loads(l)["generation"] for l in (run / "history.jsonl").read_text().splitlines()]
state = statefile.read(run / "checkpoints" / "last.pt", CHECKPOINT_FORMAT)
print(json.dumps({"resume_rc": rc, "history_generations": history,
                  "status": json.loads((run / "run.json").read_text())["status"],
                  "checkpoint_generation": state["generation"], "cuda_rng_states": len(state["rng"].get("cuda", [])),
                  "checkpoint_bytes": (run / "checkpoints" / "last.pt").stat().st_size}))
PYEOF
cat "$OUT/result.json"
$PY - "$RUN" <<'PYEOF'
import sys
from pathlib import Path
p = Path(sys.argv[1]) / "checkpoints" / "last.pt"
raw = bytearray(p.read_bytes()); raw[len(raw) // 2] ^= 4; p.write_bytes(bytes(raw))
PYEOF
$PY -m eco.run --resume "$RUN" --device cuda 2> "$OUT/flip.err"; FLIP_RC=$?
echo "{\"bit_flip_resume_rc\": $FLIP_RC, \"refused_as_damaged\": $(grep -q damaged "$OUT/flip.err" && echo true || echo false)}" >> "$OUT/result.json"
cat "$OUT/result.json"
echo "# $(date -u +%FT%TZ) done"
