#!/usr/bin/env bash
# The GPU check, one short script (under 10 minutes on one GPU): the device-generic tests on the device,
# one fast-preset training on lego (fp32, then --precision auto: bf16 on CUDA) with its held-out PSNR and
# steps/s, one render, fern through `rawfield train --size 504 --seconds 240` + `rawfield eval`, and the live viewer's
# render times on that run (viewer_bench.py); the log goes to
# benchmarks/results/gpu_check_<device>.log (+ .json/.md).
#   bash benchmarks/gpu_check.sh                # on a CUDA machine
#   bash benchmarks/gpu_check.sh --device cpu   # the dry run on any machine (a short training)
# --mlp-curve runs, instead, the radiance benchmark's fast-vs-paper-MLP comparison to convergence on the
# device (lego 100 px, 10 held-out views; the fast field to 9000 steps, the MLP to 30000 — 8.5 passes over
# the training rays; both fields on the same device, so their seconds compare); results in
# benchmarks/results/radiance_mlp_<device>/ (with --device cpu: the quick budgets, a dry run).
# On a lent machine (bare, offline): stage .device/ here first (bash benchmarks/gpu_prepare.sh) and carry it.
# Without .venv the image's python3 runs this checkout (PYTHONPATH) with the carried wheels and data; all it
# writes is also copied to the device tool's $OUT on exit, so the logs come back even after a failure.
set -uo pipefail
cd "$(dirname "$0")/.."
DEVICE_OUT=${OUT:-}
DEVICE=cuda
MODE=check
while [[ $# -gt 0 ]]; do
  case "$1" in
    --device) DEVICE="$2"; shift 2 ;;
    --mlp-curve) MODE=mlp-curve; shift ;;
    *) echo "unknown option $1 (use --device DEV, --mlp-curve)" >&2; exit 2 ;;
  esac
done
if [[ -z "${PY:-}" ]]; then
  if [[ -x .venv/bin/python ]]; then PY=.venv/bin/python; else PY=python3; fi
fi
[[ "$PY" == */* && "$PY" != /* ]] && PY="$PWD/$PY"  # the steps below run from benchmarks/
if [[ "$PY" != "$PWD/.venv/bin/python" ]]; then  # another interpreter (the image's): this checkout, not an install
  if compgen -G ".device/whl/*.whl" > /dev/null; then
    "$PY" -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target /tmp/site \
      .device/whl/*.whl || exit 1
    export PYTHONPATH="/tmp/site:$PWD${PYTHONPATH:+:$PYTHONPATH}"
  else
    export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"
  fi
fi
if [[ -z "${RAWFIELD_SHARED_DATA:-}" && -d .device/data ]]; then export RAWFIELD_SHARED_DATA="$PWD/.device/data"; fi
KIND=${DEVICE%%:*}
mkdir -p benchmarks/results
if [[ "$MODE" == "mlp-curve" ]]; then
  RES=benchmarks/results/radiance_mlp_${KIND}
  mkdir -p "$RES"
  if [[ -n "$DEVICE_OUT" ]]; then trap 'cp "$RES"/* "$DEVICE_OUT"/ 2>/dev/null' EXIT; fi
  BUDGETS=(--steps 250,500,1000,2000,4000,9000 --mlp-steps 2500,5000,10000,20000,30000)
  [[ "$KIND" == "cpu" ]] && BUDGETS=(--quick)
  (cd benchmarks && PYTHONUNBUFFERED=1 "$PY" radiance_bench.py --device "$DEVICE" --models fast,mlp "${BUDGETS[@]}" \
    --out "../$RES") 2>&1 | tee "$RES/run.log"
  exit "${PIPESTATUS[0]}"
fi
if [[ -n "$DEVICE_OUT" ]]; then trap 'cp benchmarks/results/gpu_check_"${KIND}"* "$DEVICE_OUT"/ 2>/dev/null' EXIT; fi
STEPS=3000; [[ "$KIND" == "cpu" ]] && STEPS=60
LOG=benchmarks/results/gpu_check_${KIND}.log
{
  echo "# gpu_check $(date -u +%F' '%T) device=$DEVICE"
  "$PY" -c "import torch; print('torch', torch.__version__, 'cuda', torch.cuda.is_available(), torch.cuda.device_count())"
  RAWFIELD_TEST_DEVICE=$DEVICE "$PY" -m pytest -q -p no:cacheprovider tests/radiance tests/stability/test_radiance_stability.py \
    tests/isp/test_merge.py::test_merges_create_every_tensor_on_the_frames_device
  tests=$?
  (cd benchmarks && "$PY" gpu_check.py --device "$DEVICE" --steps $STEPS) &&
    (cd benchmarks && "$PY" gpu_check.py --device "$DEVICE" --steps $STEPS --precision auto)  # bf16 where it pays
  runs=$?
  # fern through the command line a user types: NDC, 1-in-8 held out, a few GPU minutes (CPU dry run: 20 s)
  FERN=${RAWFIELD_SHARED_DATA:-../shared/data}/multiview/fern
  if [[ -d "$FERN" ]]; then
    SECS=240; [[ "$KIND" == "cpu" ]] && SECS=20
    rm -rf /tmp/gpu_check_fern
    "$PY" -m rawfield train "$FERN" -o /tmp/gpu_check_fern --size 504 --seconds $SECS --device "$DEVICE" &&
      "$PY" -m rawfield eval /tmp/gpu_check_fern --json --no-images --device "$DEVICE" \
        > benchmarks/results/gpu_check_${KIND}_fern.json
    runs=$(( runs || $? ))
    # the live viewer's coarse and full images on the fern run, on the device (issue 49's full speed on CUDA;
    # the CPU dry run: two views, no open aperture, whose 8 lens samples take minutes a view there)
    VIEWS=(--views 6); [[ "$KIND" == "cpu" ]] && VIEWS=(--views 2 --pinhole-only)
    (cd benchmarks && "$PY" viewer_bench.py /tmp/gpu_check_fern --device "$DEVICE" --out results \
      --name gpu_check_${KIND}_viewer "${VIEWS[@]}")
    runs=$(( runs || $? ))
  fi
  echo "# tests exit $tests, trainings exit $runs"
  [[ $tests -eq 0 && $runs -eq 0 ]]
} 2>&1 | tee "$LOG"
exit "${PIPESTATUS[0]}"
