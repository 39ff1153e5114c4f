#!/usr/bin/env bash
# The device check of a GPU machine, in one script (about 8 minutes on one H100, set-up
# included): the CUDA tests (`pytest -m gpu`: graph capture, a step that never waits,
# warp-on-CUDA vs MuJoCo C parity, two training iterations end to end and their resume),
# env-only and training-loop throughput at 1024 and 4096 environments, and a short training
# run from a pretrained checkpoint when one is given. It writes a markdown report.
#
#   benchmarks/gpu_check.sh [--cpu] [--wheels DIR] [--corpus MANIFEST] [--init-from CKPT]
#                           [--train-s SECONDS] [--out FILE]
#
# --cpu       the same steps on Warp's CPU device at toy sizes (tests this script without a GPU;
#             the report then goes to a temporary file unless --out is given)
# --wheels    a folder of wheels installed with pip --no-index first, for a machine without
#             bwm's dependencies (mujoco, mujoco-warp, warp-lang, mjlab, tyro, mink, ...)
# --corpus    a corpus manifest to time on (default: the sample clips if present, else
#             synthetic clips)
# --init-from a checkpoint to continue training from for --train-s seconds (default 300);
#             without one (or with no such file) the step is skipped and says so
set -uo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
cd "$ROOT"
CPU=0 WHEELS="" CORPUS="" INIT="" TRAIN_S=300 OUT=""
while [ $# -gt 0 ]; do
  case "$1" in
    --cpu) CPU=1 ;;
    --wheels) WHEELS="$2"; shift ;;
    --corpus) CORPUS="$2"; shift ;;
    --init-from) INIT="$2"; shift ;;
    --train-s) TRAIN_S="$2"; shift ;;
    --out) OUT="$2"; shift ;;
    *) echo "unknown argument $1" >&2; exit 2 ;;
  esac
  shift
done
PY="${PYTHON:-python3}"
export PYTHONUNBUFFERED=1 PYTHONPATH="$ROOT/src:$ROOT${PYTHONPATH:+:$PYTHONPATH}"
if [ -n "$WHEELS" ]; then
  "$PY" -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade \
    --target /tmp/bwm-site "$WHEELS"/*.whl || exit 1
  export PYTHONPATH="$PYTHONPATH:/tmp/bwm-site"
fi
if [ "$CPU" = 1 ]; then
  # Warp's CPU device is slow and a shared CPU slower: toy sizes, generous time limits.
  DEVICE=cpu SIZES="4 8" ITERS=1 SCALE=6 TRAIN_S=$(( TRAIN_S < 60 ? TRAIN_S : 60 ))
  OUT="${OUT:-${TMPDIR:-/tmp}/gpu_check_cpu.md}"
  TRAIN_ARGS="--preset cpu-small --sim warp --device cpu --num-envs 8 --ppo.num-steps-per-env 4"
else
  DEVICE=cuda SIZES="1024 4096" ITERS=3 SCALE=1
  OUT="${OUT:-$ROOT/benchmarks/results/gpu/$(date -u +%F).md}"
  TRAIN_ARGS="--preset paper-gpu"
fi
export BWM_GPU_CHECK_DEVICE="$DEVICE"
LOG="$(mktemp -d)"
mkdir -p "$(dirname "$OUT")"
START=$(date +%s)
STATUS=0

step() {  # step NAME TIMEOUT_S COMMAND...: run, time, keep the output for the report
  local name="$1" limit=$(( $2 * SCALE )); shift 2
  local t0=$(date +%s) rc
  echo "== $name" >&2
  timeout "$limit" "$@" >"$LOG/$name.txt" 2>&1; rc=$?
  echo "$name|$rc|$(( $(date +%s) - t0 ))" >>"$LOG/steps"
  tail -n 3 "$LOG/$name.txt" >&2
  [ $rc -eq 0 ] || STATUS=1
}

step versions 120 "$PY" -c "
import torch, mujoco, warp, mujoco_warp
name = torch.cuda.get_device_name(0) if torch.cuda.is_available() else 'no CUDA device'
print(f'torch {torch.__version__}, mujoco {mujoco.__version__}, warp {warp.__version__}, '
      f'mujoco_warp {getattr(mujoco_warp, \"__version__\", \"?\")}; {name}')"
step tests 300 "$PY" -m pytest -q -m gpu -p no:cacheprovider tests/gpu \
  tests/sim/test_backends.py::test_cuda_graph_matches_mujoco
for n in $SIZES; do
  step "throughput_$n" 240 "$PY" benchmarks/train_throughput.py --sim warp --device "$DEVICE" \
    --num-envs "$n" --iterations "$ITERS" ${CORPUS:+--corpus "$CORPUS"} \
    $([ "$CPU" = 1 ] && echo "--policy mlp --synthetic")
done
if [ -n "$INIT" ] && [ -f "$INIT" ]; then
  # A time-limited run: SIGTERM at the end is the expected way out (rc 124).
  timeout "$TRAIN_S" "$PY" -m bwm train $TRAIN_ARGS --init-from "$INIT" --iterations 1000000 \
    --save-interval 20 --no-progress --out-dir "$LOG/train" ${CORPUS:+--corpus "$CORPUS"} \
    >"$LOG/train.txt" 2>&1
  rc=$?; [ $rc -eq 124 ] && rc=0
  echo "train_from_pretrained|$rc|$TRAIN_S" >>"$LOG/steps"
  [ $rc -eq 0 ] || STATUS=1
else
  echo "no pretrained checkpoint given (--init-from) or found: training step skipped" \
    >"$LOG/train.txt"
  echo "train_from_pretrained|skipped|0" >>"$LOG/steps"
fi

{
  echo "# GPU check, $(date -u '+%F %H:%M UTC')"
  echo
  echo "Device: $DEVICE. $(cat "$LOG/versions.txt" | tail -n 1)"
  echo "Commit: $(git -C "$ROOT" rev-parse --short HEAD 2>/dev/null || echo unknown)."
  echo "Total: $(( $(date +%s) - START )) s."
  echo
  echo "| step | exit | seconds |"
  echo "| --- | --- | --- |"
  while IFS='|' read -r name rc secs; do echo "| $name | $rc | $secs |"; done <"$LOG/steps"
  echo
  echo "## Tests"
  echo '```'
  grep -v "^Module " "$LOG/tests.txt" | tail -n 15
  echo '```'
  for n in $SIZES; do
    echo
    echo "## Throughput, $n environments"
    echo '```'
    grep -E "^(policy|env only|rollout|update|whole|peak|KV)" "$LOG/throughput_$n.txt" ||
      grep -v "^Module " "$LOG/throughput_$n.txt" | tail -n 15
    echo '```'
  done
  echo
  echo "## Training from a pretrained checkpoint"
  echo '```'
  tail -n 8 "$LOG/train.txt"
  echo '```'
} >"$OUT"
echo "report: $OUT (exit $STATUS)"
exit $STATUS
