#!/usr/bin/env bash
# Everything a short GPU window should measure, in one call (docs/gpu.md): builds fibertune in
# the minimal configuration against the host's PyTorch, then runs each check as a step and
# writes what it measured.
#
# Prepare here, on the Debian machine with the full build (once per change of the carried files):
#   scripts/gpu_carry.sh                       # .carry/: header-only libraries, zlib, SentencePiece,
#                                              # a 4-episode PNG pick-place dataset (about 6 MB)
# On the GPU host, from the repository root, with .carry/ beside it (16 cores: about 10 minutes):
#   OUT=/path/to/results scripts/gpu_check.sh
# Dry run on this CPU (the full pi05 rows and NCCL are skipped there):
#   DEVICE=cpu scripts/gpu_check.sh
#
# Environment: DEVICE (cuda | cpu; default cuda), OUT (default gpu_check_out/), CARRY (.carry),
# BUILD (build-gpu), JOBS (nproc), FULL_PI05 (1 on cuda, 0 on cpu), TORCH_PREFIX (LibTorch's
# CMake prefix; default: python3's torch, else the system's).
#
# Output, two files (a device window brings back few): OUT/gpu_check.json, {"device", "steps":
# [{"name", "ok", "seconds", "result": the step's JSON}]}, and OUT/gpu_check.tar.gz with one
# NAME.json and NAME.log per step. A failed step is recorded and the next one runs; the exit
# status is the number of failed steps (0: all passed).
set -uo pipefail

repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
DEVICE="${DEVICE:-cuda}"
OUT="${OUT:-$repo/gpu_check_out}"
CARRY="${CARRY:-$repo/.carry}"
BUILD="${BUILD:-$repo/build-gpu}"
JOBS="${JOBS:-$(nproc)}"
if [[ "$DEVICE" == cpu ]]; then FULL_PI05="${FULL_PI05:-0}"; else FULL_PI05="${FULL_PI05:-1}"; fi
steps="$(mktemp -d)"
runs="$steps/runs"
ft="$BUILD/tools/fibertune/fibertune"
dataset="$CARRY/data/pickplace_png"
mkdir -p "$OUT" "$runs"
failed=0

# step NAME COMMAND...: runs COMMAND with its output in NAME.log; NAME.json is what it wrote there
# (or {} when it wrote none); records ok and seconds.
step() {
  local name="$1"; shift
  local start=$SECONDS status=0
  echo "== $name: $*" | tee "$steps/$name.log"
  "$@" >>"$steps/$name.log" 2>&1 || status=$?
  [[ -s "$steps/$name.json" ]] || echo '{}' >"$steps/$name.json"
  python3 - "$steps/$name.json" "$name" "$status" "$((SECONDS - start))" >>"$steps/steps.jsonl" <<'EOF'
import json, sys
path, name, status, seconds = sys.argv[1:]
try:
    result = json.load(open(path))
except ValueError as e:
    result = {"unreadable": str(e)}
print(json.dumps({"name": name, "ok": status == "0", "exit_status": int(status), "seconds": int(seconds), "result": result}))
EOF
  if [[ $status -eq 0 ]]; then echo "   ok ($((SECONDS - start)) s)"; else echo "   FAILED ($status); see $name.log"; tail -5 "$steps/$name.log"; failed=$((failed + 1)); fi
}

versions() {
  python3 - "$DEVICE" >"$steps/versions.json" <<'EOF'
import json, shutil, subprocess, sys
out = {"device": sys.argv[1]}
try:
    import torch
    out["torch"] = torch.__version__
    out["cuda"] = torch.version.cuda
    out["gpus"] = [torch.cuda.get_device_name(i) for i in range(torch.cuda.device_count())]
    out["cmake_prefix"] = torch.utils.cmake_prefix_path
except ImportError:
    out["torch"] = "python3 has no torch; the system LibTorch is used"
for tool in ("nvidia-smi", "nvcc", "cmake", "c++"):
    if shutil.which(tool):
        arg = "-L" if tool == "nvidia-smi" else "--version"
        out[tool] = subprocess.run([tool, arg], capture_output=True, text=True).stdout.strip().splitlines()[:4]
print(json.dumps(out, indent=2))
EOF
}

configure_and_build() {
  local prefix="${TORCH_PREFIX:-$(python3 -c 'import torch; print(torch.utils.cmake_prefix_path)' 2>/dev/null)}"
  local args=(-DFIBERTUNE_MINIMAL=ON -DFIBERTUNE_BUILD_TESTS=OFF -DFIBERTUNE_BUILD_FUZZERS=OFF
              -DCMAKE_BUILD_TYPE=Release -DFIBERTUNE_HEADERS_DIR="$CARRY/headers"
              -DFIBERTUNE_SENTENCEPIECE_ROOT="$CARRY/sentencepiece" -DFIBERTUNE_CODECS_ROOT="$CARRY/codecs")
  [[ -n "$prefix" ]] && args+=(-DCMAKE_PREFIX_PATH="$prefix")
  # The host's zlib when it has the headers, else the carried static copy.
  [[ -e /usr/include/zlib.h ]] || args+=(-DZLIB_ROOT="$CARRY/zlib")
  command -v ninja >/dev/null && [[ ! -f "$BUILD/CMakeCache.txt" ]] && args+=(-G Ninja)
  cmake -S "$repo" -B "$BUILD" "${args[@]}" &&
    cmake --build "$BUILD" --target fibertune --parallel "$JOBS" &&
    "$ft" --version
}

# train NAME DTYPE STEPS [extra overrides]: a pi05-tiny FiberTune run on the carried dataset. The
# learning-rate schedule is fixed in steps (not scaled to train.steps), so that a run stopped
# at step 10 and resumed follows the same schedule as one run straight through.
train() {
  local name="$1" dtype="$2" steps="$3"; shift 3
  "$ft" train --train.output_dir="$runs/$name" --train.steps="$steps" --train.device="$DEVICE" \
    --train.log_every=1 --train.save_every=10 --train.keep_last=0 --train.seed=7 \
    --policy.name=pi05-tiny --policy.dtype="$dtype" --teacher.name=radio-tiny \
    --data.dataset="$dataset" --data.batch_size=8 --data.num_workers=2 \
    --optim.lr=1e-3 --schedule.peak_lr=1e-3 --schedule.decay_lr=1e-4 --schedule.warmup_steps=5 \
    --schedule.decay_steps=50 --schedule.scale_to_steps=false \
    --objective.variant=fibertune --objective.aux_warmup_steps=0 "$@"
}

# The loss falls and stays finite: mean task loss of the last 10 logged steps below the first 10.
check_training() {
  local name="$1" dtype="$2"
  train "$name" "$dtype" 50 && python3 - "$runs/$name/metrics.jsonl" >"$steps/$name.json" <<'EOF'
import json, math, sys
rows = [json.loads(line) for line in open(sys.argv[1])]
# A non-finite value is written as null.
finite = all(isinstance(r.get(k), (int, float)) and math.isfinite(r[k]) for r in rows for k in ("task_loss", "grad_norm"))
task = [r["task_loss"] if isinstance(r["task_loss"], (int, float)) else math.nan for r in rows]
first, last = sum(task[:10]) / 10, sum(task[-10:]) / 10
print(json.dumps({"steps": len(rows), "task_loss_first10": first, "task_loss_last10": last, "all_finite": finite,
                  "samples_per_s_median": sorted(r["samples_per_s"] for r in rows[5:])[len(rows[5:]) // 2]}))
sys.exit(0 if finite and last < first else 1)
EOF
}

# 20 steps straight, and 10 steps then a resumed 10: the same losses and bit-identical weights.
check_resume() {
  train resume_straight float32 20 && train resume_split float32 10 && train resume_split float32 20 --train.resume=true &&
    python3 - "$runs/resume_straight" "$runs/resume_split" >"$steps/resume.json" <<'EOF'
import hashlib, json, sys
def losses(run):
    return {r["step"]: r["task_loss"] for r in map(json.loads, open(run + "/metrics.jsonl"))}
def digest(run):
    return hashlib.sha256(open(run + "/checkpoints/last/pretrained_model/model.safetensors", "rb").read()).hexdigest()
a, b = losses(sys.argv[1]), losses(sys.argv[2])
same_losses = a == b
same_weights = digest(sys.argv[1]) == digest(sys.argv[2])
worst = max(abs(a[s] - b.get(s, float("nan"))) for s in a)
print(json.dumps({"losses_equal": same_losses, "weights_bit_identical": same_weights, "max_loss_diff": worst}))
sys.exit(0 if same_losses and same_weights else 1)
EOF
}

gpu_count() { command -v nvidia-smi >/dev/null && nvidia-smi -L 2>/dev/null | grep -c '^GPU' || echo 0; }

step versions versions
step build configure_and_build
if [[ -x "$ft" ]]; then
  step objective_bench "$ft" objective bench --device "$DEVICE" --json "$steps/objective_bench.json"
  for dtype in float32 bfloat16; do
    step "model_bench_tiny_$dtype" "$ft" model bench --config pi05-tiny --batch 8 --device "$DEVICE" --dtype "$dtype" \
      --json "$steps/model_bench_tiny_$dtype.json"
  done
  if [[ "$FULL_PI05" == 1 ]]; then
    for batch in 1 8; do
      step "model_bench_pi05_b$batch" "$ft" model bench --config pi05 --batch "$batch" --cameras 3 --repeat 3 \
        --device "$DEVICE" --dtype bfloat16 --json "$steps/model_bench_pi05_b$batch.json"
    done
  fi
  step teacher_bench "$ft" model bench-teacher --variants radio-tiny,radio-l --device "$DEVICE" \
    --json "$steps/teacher_bench.json"
  step train_float32 check_training train_float32 float32
  if [[ "$DEVICE" != cpu ]]; then step train_bfloat16 check_training train_bfloat16 bfloat16; fi
  step resume check_resume
  if [[ "$DEVICE" != cpu && "$(gpu_count)" -ge 2 ]]; then
    step nccl_2_ranks "$ft" train --nproc-per-node 2 --train.output_dir="$runs/nccl" --train.steps=20 \
      --train.device=cuda --policy.name=pi05-tiny --teacher.name=radio-tiny --data.dataset="$dataset" \
      --data.batch_size=4 --data.drop_last=true --objective.variant=fibertune
  fi
fi

python3 - "$steps/steps.jsonl" "$DEVICE" "$failed" >"$OUT/gpu_check.json" <<'EOF'
import json, sys
steps = [json.loads(line) for line in open(sys.argv[1])]
print(json.dumps({"device": sys.argv[2], "failed_steps": int(sys.argv[3]), "steps": steps}, indent=2))
EOF
tar -czf "$OUT/gpu_check.tar.gz" -C "$steps" --exclude runs --exclude steps.jsonl .
rm -rf "$steps"
echo "gpu_check: $failed failed step(s); $OUT/gpu_check.json, $OUT/gpu_check.tar.gz"
exit "$failed"
