#!/usr/bin/env bash
# Train the compact 64^3 VAE on one H100, grown from the 32^3 model, and export it, ready to ship
# as eco/assets/vae/grid64.pt (configs/vae/grid64-grow.yaml says why: 8 channels and no residual
# blocks at 64^3, the 32^3 model's channels below; 3.72M parameters, 8.5 MB as fp16).
#
# Expected run time: MINUTES of training (default 18) + about 4 minutes (35 s of benchmarks, ~2 min
# of start-up: 2000 valid 64^3 designs for the latent stats and 256 held-out ones, on one core;
# ~1.5 min of final export and evaluation on 1000 held-out designs). The default does NOT fit one
# 10-minute call: run it detached and poll, as scripts/gpu/vae32.sh says (with /tmp/v64), or in
# the foreground with MINUTES=4.
#
# It is scripts/gpu/vae32.sh with NAME=vae64, CONFIG=configs/vae/grid64-grow.yaml,
# GROW=eco/assets/vae/grid32.pt (GROW_LINEAGE its .json) and BATCH 64; every option there applies
# (W, R, CL, SEED, LR, COUNT, RUN, INIT, LINEAGE, DRY). Files in DIR (default $OUT): vae64.log,
# bench.json, metrics.jsonl, vae64.pt (fp16 export, rewritten every 500 steps), vae64.json, DONE.
# Until grid32.pt ships, pass GROW=path/to/a/32^3/export.pt (carried in the tree) and its
# GROW_LINEAGE; with neither it stops at once saying so.
# 64^3 data: a valid 64^3 design costs ~4x a 32^3 one (a generation and a compile of ~1.9 designs),
# so the run is data-bound at any reuse the config allows; R is fitted up to 16 (RMAX) from the
# measured rates. Later windows continue the export: INIT=vae64.pt LINEAGE=vae64.json SEED=12.
set -u
here=$(dirname "$0")
batch=${BATCH:-64}
[ "${DRY:-0}" = 1 ] && batch=${BATCH:-4}  # a CPU dry run: 4 designs of 64^3 a step
NAME=vae64 CONFIG=${CONFIG:-configs/vae/grid64-grow.yaml} GROW=${GROW:-eco/assets/vae/grid32.pt} BATCH=$batch \
  exec bash "$here/vae32.sh" "$@"
