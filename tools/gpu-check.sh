#!/usr/bin/env bash
# On a machine with a CUDA GPU: set-up and release build, the test suite's trainer and
# recovery tests on CUDA (PCMF_TEST_DEVICE=cuda; failures are reported, not fatal, so the
# figures below still come), then on CUDA a training-step benchmark (pcmf bench-train, PyTorch
# beside it) and one epoch of the paper preset on a real store, printing step time, samples/s
# and the GPU's memory in use. Writes under OUT (default out/gpu-check). The store is built
# from STORE_CONFIG (default configs/default.toml) unless it exists.
#   bash tools/gpu-check.sh [OUT] [STORE_CONFIG]
# DEVICE=cpu runs the same steps on the CPU, smaller (a rehearsal of the script on a machine
# without a GPU; give it a small STORE_CONFIG: the paper preset is slow on a CPU).
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-out/gpu-check}"
config="${2:-configs/default.toml}"
device="${DEVICE:-cuda}"
bash tools/setup-python.sh > /dev/null
cargo build --release
pcmf=target/release/pcmf
gpu=false
if [ "$device" != cpu ]; then
    command -v nvidia-smi > /dev/null || { echo "gpu-check: no nvidia-smi: not a CUDA machine (DEVICE=cpu rehearses on the CPU)" >&2; exit 1; }
    nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv
    gpu=true
fi
mkdir -p "$out"
echo "== tests on $device (tests/train.rs, tests/infer.rs, tests/scale.rs)"
if PCMF_TEST_DEVICE="$device" cargo test --release --test train --test infer --test scale 2>&1 | tee "$out/tests-$device.log" | grep -E "^test |test result"; then :; fi
if grep -q "test result: FAILED" "$out/tests-$device.log"; then echo "gpu-check: some tests failed on $device (see $out/tests-$device.log)" >&2; fi
echo "== training step, $device (median of 5)"
if $gpu; then
    "$pcmf" bench-train --device "$device" --width 0.25,1 --points 4096,20000 --batch 40 --steps 5
else
    "$pcmf" bench-train --device cpu --width 0.25 --points 4096 --batch 8 --steps 2
fi
[ -d "$out/store.zarr" ] || "$pcmf" build --config "$config" --out "$out/store.zarr" --quiet
echo "== loader on this machine's cores"
"$pcmf" bench-loader --store "$out/store.zarr" --batches 20
echo "== one epoch of the paper preset on $device"
rm -rf "$out/paper-shift"
if $gpu; then
    ( while sleep 5; do nvidia-smi --query-gpu=memory.used --format=csv,noheader; done ) > "$out/gpu-memory.log" &
    watcher=$!
    "$pcmf" train --task shift --store "$out/store.zarr" --preset paper --epochs 1 --device "$device" --out "$out/paper-shift"
    kill "$watcher" 2> /dev/null || true
else
    # The preset's batch of 40 in 4 micro-batches peaks at 13.6 GB of host memory and takes a
    # minute a step here; the rehearsal runs 8 in 2.
    printf 'preset = "paper"\n[data]\nbatch_size = 8\naccumulate = 2\n' > "$out/paper-cpu.toml"
    "$pcmf" train --task shift --store "$out/store.zarr" --config "$out/paper-cpu.toml" --epochs 1 --device cpu --out "$out/paper-shift"
fi
tail -1 "$out/paper-shift/metrics.jsonl"
if $gpu; then echo "peak GPU memory used: $(sort -n "$out/gpu-memory.log" | tail -1 || echo '?')"; fi
