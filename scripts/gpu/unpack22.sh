#!/usr/bin/env bash
# Unpack the experts that scripts/gpu/pretrain22.sh trained into eco/assets/experts/:
#   bash scripts/gpu/unpack22.sh RESULTS/experts22.tar.gz
# per demo D (its config's demo name): D-16.pt (the expert) and D-16.json (its sidecar: command,
# validation return, cost, the iteration kept). Each expert must be an expert file of this eco (an
# eco.statefile, format eco.policy.expert/2, which opening cannot make run code); an older torch file
# is refused here: convert it first with python -m eco.run.upgrade FILE --trust (your own files only).
set -eu
TAR=${1:?give the path of experts22.tar.gz}
PY=${PYTHON:-python}
TMP=$(mktemp -d)
tar -xzf "$TAR" -C "$TMP"
mkdir -p eco/assets/experts
for N in 1 2 3; do
  DEMO=$(sed -n 's/^demo: //p' configs/pretrain/demo$N-16.yaml)
  $PY -c "import sys; from eco.policy.expert import read_expert_file; read_expert_file(sys.argv[1])" "$TMP/demo$N/expert.pt" \
    || { echo "demo$N: $TMP/demo$N/expert.pt is not an expert file of this eco (see above); nothing copied for it" >&2; exit 1; }
  cp "$TMP/demo$N/expert.pt" "eco/assets/experts/$DEMO-16.pt"
  cp "$TMP/demo$N/expert.json" "eco/assets/experts/$DEMO-16.json"
  echo "eco/assets/experts/$DEMO-16.{pt,json}"
done
