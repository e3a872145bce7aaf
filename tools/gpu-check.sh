#!/usr/bin/env bash
# On a machine with a CUDA GPU: set-up and release build, the test suite's trainer and
# recovery tests on CUDA (PCMF_TEST_DEVICE=cuda; failures are reported, not fatal, so the
# figures below still come), then on CUDA a training-step benchmark (pcmf bench-train, PyTorch beside it) and one epoch of the paper preset on a real
# store, printing step time, samples/s and the GPU's memory in use. Writes under OUT
# (default out/gpu-check). The store is built from STORE_CONFIG (default configs/default.toml)
# unless it exists.
#   bash tools/gpu-check.sh [OUT] [STORE_CONFIG]
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-out/gpu-check}"
config="${2:-configs/default.toml}"
bash tools/setup-python.sh > /dev/null
cargo build --release
pcmf=target/release/pcmf
command -v nvidia-smi > /dev/null || { echo "gpu-check: no nvidia-smi: not a CUDA machine" >&2; exit 1; }
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv
mkdir -p "$out"
echo "== tests on CUDA (tests/train.rs, tests/infer.rs, tests/scale.rs)"
if PCMF_TEST_DEVICE=cuda cargo test --release --test train --test infer --test scale 2>&1 | tee "$out/tests-cuda.log" | grep -E "^test |test result"; then :; fi
grep -q "test result: FAILED" "$out/tests-cuda.log" && echo "gpu-check: some tests failed on CUDA (see $out/tests-cuda.log)" >&2
echo "== training step, CUDA (median of 5)"
"$pcmf" bench-train --device cuda --width 0.25,1 --points 4096,20000 --batch 40 --steps 5
[ -d "$out/store.zarr" ] || "$pcmf" build --config "$config" --out "$out/store.zarr"
echo "== loader on this machine's cores"
"$pcmf" bench-loader --store "$out/store.zarr" --batches 20
echo "== one epoch of the paper preset on CUDA"
rm -rf "$out/paper-shift"
( while sleep 5; do nvidia-smi --query-gpu=memory.used --format=csv,noheader; done ) > "$out/gpu-memory.log" &
watcher=$!
"$pcmf" train --task shift --store "$out/store.zarr" --preset paper --epochs 1 --device cuda --out "$out/paper-shift"
kill "$watcher" 2> /dev/null || true
tail -1 "$out/paper-shift/metrics.jsonl"
echo "peak GPU memory used: $(sort -n "$out/gpu-memory.log" | tail -1 || echo '?')"
