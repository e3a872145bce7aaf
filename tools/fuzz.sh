#!/usr/bin/env bash
# Runs every fuzz target (fuzz/fuzz_targets/) for SECONDS each (default 60), starting from the
# checked-in seeds (fuzz/seeds/<target>/; the corpus grows in fuzz/corpus/, ignored by git),
# and prints the inputs run and the crashes found per target. Installs cargo-fuzz when it is
# missing; the sanitizer flags are nightly-only, so the stable toolchain is told to allow them
# (RUSTC_BOOTSTRAP=1). The fuzz crate builds the library without the trainer (no libtorch).
#   bash tools/fuzz.sh [SECONDS] [TARGET...]
# A crash's input is left in fuzz/artifacts/<target>/; once fixed, copy it into
# tests/fuzz-regressions/ named <target>-<what>, where the normal suite replays it.
set -euo pipefail
cd "$(dirname "$0")/../fuzz"
secs="${1:-60}"
shift || true
export RUSTC_BOOTSTRAP=1
if ! cargo fuzz --version > /dev/null 2>&1; then
  cargo install cargo-fuzz --locked
fi
targets=("$@")
if [ ${#targets[@]} -eq 0 ]; then
  mapfile -t targets < <(cargo fuzz list)
fi
cargo fuzz build -O
printf '%-12s %12s %8s %8s  %s\n' target inputs per-s crashes artifacts
found=0
for t in "${targets[@]}"; do
  corpus="corpus/$t"
  art="artifacts/$t"
  mkdir -p "$corpus" "$art"
  cp -n "seeds/$t"/* "$corpus"/ 2> /dev/null || true
  log="$(mktemp)"
  before="$(ls "$art" | wc -l)"
  # A run stops at its first crash (so 0 or 1 per target and run).
  cargo fuzz run -O "$t" "$corpus" -- -max_total_time="$secs" -rss_limit_mb=2048 -malloc_limit_mb=2048 \
    -timeout=10 -print_final_stats=1 -artifact_prefix="$art/" > "$log" 2>&1 || true
  runs="$(grep -oE 'stat::number_of_executed_units: *[0-9]+' "$log" | grep -oE '[0-9]+$' | tail -1)"
  runs="${runs:-$(grep -oE '^#[0-9]+' "$log" | tail -1 | tr -d '#')}"
  crashes=$(( $(ls "$art" | wc -l) - before ))
  found=$(( found + crashes ))
  printf '%-12s %12s %8s %8s  %s\n' "$t" "${runs:-?}" "$(( ${runs:-0} / (secs > 0 ? secs : 1) ))" "$crashes" "$( [ "$crashes" -gt 0 ] && echo "fuzz/$art" || echo -)"
  if [ "$crashes" -gt 0 ]; then
    grep -m1 -E 'panicked|ERROR: ' "$log" | sed 's/^/    /' || true
  fi
  rm -f "$log"
done
[ "$found" -eq 0 ]
