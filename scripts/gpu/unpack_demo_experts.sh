#!/usr/bin/env bash
# Unpack the experts that scripts/gpu/pretrain_demo_experts.sh trained into eco/assets/experts/:
#   bash scripts/gpu/unpack_demo_experts.sh RESULTS/experts22.tar.gz
# per demo D (its config's demo name): D-16.pt (the expert) and D-16.json (its sidecar: command,
# validation return, cost, the iteration kept). Each expert must be an expert file of this eco (an
# eco.statefile, format eco.policy.expert/2, which opening cannot make run code); an older torch file
# is refused here: convert it first with eco upgrade FILE --trust (your own files only).
set -eu
TAR=${1:?give the path of experts22.tar.gz}
PY=${PYTHON:-python}
TMP=$(mktemp -d)
tar -xzf "$TAR" -C "$TMP"
# every expert is checked before any is copied (one line each on failure, nothing copied then)
$PY - "$TMP"/demo1/expert.pt "$TMP"/demo2/expert.pt "$TMP"/demo3/expert.pt <<'PYEOF' || { echo "unpack22: nothing copied" >&2; exit 1; }
import sys
from eco.policy.expert import read_expert_file
bad = 0
for path in sys.argv[1:]:
    try:
        read_expert_file(path)
    except ValueError as err:
        print(f"unpack22: {err}", file=sys.stderr)
        bad += 1
sys.exit(1 if bad else 0)
PYEOF
mkdir -p eco/assets/experts
for N in 1 2 3; do
  DEMO=$(sed -n 's/^demo: //p' configs/pretrain/demo$N-16.yaml)
  cp "$TMP/demo$N/expert.pt" "eco/assets/experts/$DEMO-16.pt"
  cp "$TMP/demo$N/expert.json" "eco/assets/experts/$DEMO-16.json"
  echo "eco/assets/experts/$DEMO-16.{pt,json}"
done
