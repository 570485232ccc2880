#!/usr/bin/env bash
# The GPU check, one short script (under 10 minutes on one GPU): the device-generic tests on the device,
# one fast-preset training on lego (fp32, then --precision auto: bf16 on CUDA) with its held-out PSNR and
# steps/s, and one render; the log goes to
# benchmarks/results/gpu_check_<device>.log (+ .json/.md).
#   bash benchmarks/gpu_check.sh                # on a CUDA machine
#   bash benchmarks/gpu_check.sh --device cpu   # the dry run on any machine (a short training)
set -euo pipefail
cd "$(dirname "$0")/.."
DEVICE=cuda
if [[ "${1:-}" == "--device" ]]; then DEVICE="$2"; fi
PY=${PY:-.venv/bin/python}
KIND=${DEVICE%%:*}
STEPS=3000; [[ "$KIND" == "cpu" ]] && STEPS=60
LOG=benchmarks/results/gpu_check_${KIND}.log
mkdir -p benchmarks/results
{
  echo "# gpu_check $(date -u +%F' '%T) device=$DEVICE"
  $PY -c "import torch; print('torch', torch.__version__, 'cuda', torch.cuda.is_available(), torch.cuda.device_count())"
  RAWFIELD_TEST_DEVICE=$DEVICE $PY -m pytest -q -p no:cacheprovider tests/radiance tests/stability/test_radiance_stability.py \
    tests/isp/test_merge.py::test_merges_create_every_tensor_on_the_frames_device
  (cd benchmarks && ../$PY gpu_check.py --device "$DEVICE" --steps $STEPS)
  (cd benchmarks && ../$PY gpu_check.py --device "$DEVICE" --steps $STEPS --precision auto)  # bf16 where it pays
} 2>&1 | tee "$LOG"
