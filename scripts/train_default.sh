#!/usr/bin/env bash
# Reproduce the bundled default checkpoint and its model-card table from scratch (2 CPU cores).
#   bash scripts/train_default.sh            # corpus + default + ablations + table
# Writes data/synth (corpus, feature cache), runs/ (checkpoints, logs) and runs/table.{md,json};
# copies the default to assets/checkpoints/default.safetensors.
set -euo pipefail
cd "$(dirname "$0")/.."
MT=.venv/bin/memorytalker
[ -f data/synth/metadata.json ] || $MT data synth --out data/synth --seed 0
time $MT train --stage 1 --config configs/default.json --no-progress
time $MT train --stage 2 --config configs/default.json --no-progress
# ablation rows, trained by the same code
time $MT train --stage 1 --config configs/default.json --out runs/no_memory --set model.no_memory=true --no-progress
# the release's way of training the keys: a 32-slot head trained by the motion losses, and
# L_align as the release computes it (KL(K_txt.detach() || V_m), summed over frames)
time $MT train --stage 1 --config configs/default.json --out runs/motion_head_release --set model.head=motion \
  --set model.n_slots=32 --set model.key_kappa=null --set stage1.align=release --no-progress
$MT eval --data data/synth --split test --no-progress \
  --checkpoint runs/no_memory/stage1/best.safetensors --name "no memory" \
  --checkpoint runs/motion_head_release/stage1/best.safetensors --name "+ stage 1 (motion-trained head, release L_align)" \
  --checkpoint runs/default/stage1/best.safetensors --name "+ stage 1 (phone head)" \
  --checkpoint runs/default/stage2/best.safetensors --name "+ stage 2 (default)" \
  --oracle --markdown runs/table.md --json runs/table.json
mkdir -p assets/checkpoints
cp runs/default/stage2/best.safetensors assets/checkpoints/default.safetensors
.venv/bin/python scripts/model_card.py runs/table.md > assets/checkpoints/MODEL_CARD.md
