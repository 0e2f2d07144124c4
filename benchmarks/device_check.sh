#!/usr/bin/env bash
# GPU check: training and evaluation env-steps/s at the paper's shapes, and the full
# RN50 feature rate, each on the GPU beside the CPU of the same machine. Needs a CUDA device
# (exits 3 without one; CI never runs it). About 4 minutes on one H100 machine; under 8.
#   bash benchmarks/device_check.sh [cuda[:N]]
set -euo pipefail
dev=${1:-cuda}
cd "$(dirname "$0")/.."
py=${PYTHON:-.venv/bin/python}
export HF_HUB_OFFLINE=1
"$py" -c "import sys, torch; sys.exit(0 if torch.cuda.is_available() else 3)" \
  || { echo "device_check: torch sees no CUDA device" >&2; exit 3; }
uptime
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader || true
cores=$(nproc)
echo "== training + evaluation at the paper's shapes: $dev (fp32 and bf16 autocast)"
timeout 130 "$py" benchmarks/train_speed.py --shapes paper --layouts 1x1 --device "$dev" --steps 3200 --eval-episodes 256
echo "== training + evaluation at the paper's shapes: cpu (1 and $cores threads, fp32)"
timeout 170 "$py" benchmarks/train_speed.py --shapes paper --layouts 1x1 "1x$cores" --device cpu --steps 1600 --eval-episodes 128 --no-bf16
echo "== features, full RN50 (224x224): $dev"
timeout 50 "$py" benchmarks/features.py --scale full --frames 768 --batch 128 --skip-probe --device "$dev"
echo "== features, full RN50 (224x224): cpu ($cores threads)"
timeout 80 "$py" benchmarks/features.py --scale full --frames 192 --batch 32 --skip-probe --device cpu --threads "$cores"
uptime
