#!/usr/bin/env bash
# SDN fine-tuning on a GPU machine that has PyTorch with CUDA and no network,
# from a pack written by model/pack_training.py (its part-* folders, merged
# here). Trains for a fixed time, then leaves in OUT:
#   gpu.txt           the GPU and driver
#   train.log         train_sdn.py's output (held-out crop error at step 0,
#                     every --val-every steps and at the end)
#   log.jsonl         loss and s/step every 10 steps, validation points
#   sdn_weights.pt.NN the model's weights (train_sdn.py --weights-out) in
#                     pieces of at most 15 MB; `cat sdn_weights.pt.* >
#                     sdn_weights.pt` joins them
#   sdn_weights.sha256
# Then, on any machine with the full frames, export and evaluate the held-out
# frames (model/README.md, "When a GPU is lent").
#
#   scripts/gpu/sdn-train.sh PACK OUT [SECONDS [BATCH]]
# SECONDS (default 420) of training, BATCH crops a step (default 4).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
PACK="${1:?usage: sdn-train.sh PACK OUT [SECONDS [BATCH]]}"
OUT="${2:?usage: sdn-train.sh PACK OUT [SECONDS [BATCH]]}"
SECONDS_BUDGET="${3:-420}"
BATCH="${4:-4}"
PY="${PYTHON:-python3}"
mkdir -p "$OUT"

# One KITTI-layout view of all parts (symbolic links), checked against the
# manifest so a part left behind is an error here, not a smaller training set.
MERGED="$(mktemp -d)"
CKPT="$(mktemp -d)"
trap 'rm -rf "$MERGED" "$CKPT"' EXIT
"$PY" - "$PACK" "$MERGED" "$ROOT/model" <<'PYEOF'
import json, os, sys
from pathlib import Path
pack, merged = Path(sys.argv[1]), Path(sys.argv[2])
sys.path.insert(0, sys.argv[3])
from plpp_models.weights import sha256_file
parts = sorted(pack.glob("part-*"))
if not parts:
    sys.exit(f"no part-* folders in {pack}")
manifest = json.loads((parts[0] / "pack.json").read_text())
bad = []
for rel, want in manifest["files"].items():
    src = pack / rel
    if not src.is_file() or sha256_file(src) != want:
        bad.append(rel)
        continue
    dst = merged / rel.split("/", 1)[1]
    dst.parent.mkdir(parents=True, exist_ok=True)
    os.symlink(src.resolve(), dst)
if bad:
    sys.exit(f"{len(bad)} packed files missing or changed, first: {bad[0]}")
(merged / "holdout.txt").write_text(" ".join(manifest["holdout"]) + "\n")
print(f"pack: {len(manifest['train'])} training frames, held out {' '.join(manifest['holdout'])}")
PYEOF

nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv >"$OUT/gpu.txt" 2>&1 || echo "nvidia-smi failed" >>"$OUT/gpu.txt"
"$PY" -c "import torch; print('torch', torch.__version__, 'cuda', torch.cuda.is_available(), torch.cuda.get_device_name(0) if torch.cuda.is_available() else '')" | tee -a "$OUT/gpu.txt"

# PLPP_CACHE points at the pack, whose weights/ holds the PSMNet checkpoint,
# so nothing is fetched. --steps is only a bound: the time budget stops it.
set -o pipefail
read -r -a HOLDOUT < "$MERGED/holdout.txt"
PLPP_CACHE="$MERGED" "$PY" "$ROOT/model/train_sdn.py" --kitti "$MERGED" \
    --holdout "${HOLDOUT[@]}" --steps 1000000 --time-budget "$SECONDS_BUDGET" \
    --batch "$BATCH" --lr 1e-3 --lr-schedule cosine --lr-min 5e-5 \
    --val-every 250 --save-every 1000000 --threads 8 \
    --out "$CKPT" --weights-out "$CKPT/sdn_weights.pt" 2>&1 | tee "$OUT/train.log"
cp "$CKPT/log.jsonl" "$OUT/log.jsonl"
(cd "$CKPT" && sha256sum sdn_weights.pt) >"$OUT/sdn_weights.sha256"
split -b 15000000 -d "$CKPT/sdn_weights.pt" "$OUT/sdn_weights.pt."
ls -l "$OUT"
