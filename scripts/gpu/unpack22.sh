#!/usr/bin/env bash
# Unpack the experts that scripts/gpu/pretrain22.sh trained into eco/assets/experts/:
#   bash scripts/gpu/unpack22.sh RESULTS/experts22.tar.gz
# per demo D (its config's demo name): D-16.pt (the expert) and D-16.json (its sidecar: command,
# validation return, cost, the iteration kept)
set -eu
TAR=${1:?give the path of experts22.tar.gz}
TMP=$(mktemp -d)
tar -xzf "$TAR" -C "$TMP"
mkdir -p eco/assets/experts
for N in 1 2 3; do
  DEMO=$(sed -n 's/^demo: //p' configs/pretrain/demo$N-16.yaml)
  cp "$TMP/demo$N/expert.pt" "eco/assets/experts/$DEMO-16.pt"
  cp "$TMP/demo$N/expert.json" "eco/assets/experts/$DEMO-16.json"
  echo "eco/assets/experts/$DEMO-16.{pt,json}"
done
