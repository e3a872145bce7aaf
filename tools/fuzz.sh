#!/usr/bin/env bash
# Runs every fuzz target (fuzz/fuzz_targets/) for SECONDS each (default 60), starting from the
# checked-in seeds (fuzz/seeds/<target>/, small files made for the purpose) and seeds taken
# from ../shared/data/real (the corpus grows in fuzz/corpus/, ignored by git),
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
# Seeds from the shared real files (read in place, never checked in), the first byte being
# the target's format selector where it has one.
real="../../shared/data/real"
seed() { # TARGET NAME SELECTOR FILE
  [ -f "$4" ] || return 0
  mkdir -p "corpus/$1"
  { [ -n "$3" ] && printf "\\x$3"; cat "$4"; } > "corpus/$1/shared-$2"
}
seed metadata taskonomy-point_info 00 "$real/taskonomy/point_202_view_5_domain_point_info.json"
seed metadata kenburns-meta 01 "$real/kenburns/00001-meta.json"
seed metadata 7scenes-intrinsics 02 "$real/7scenes/camera-intrinsics.txt"
seed mesh cornell-box-obj 00 "$real/meshes/cornell_box/CornellBox-Original.obj"
seed depth_png 7scenes "" "$real/7scenes/frame-000000.depth.png"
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
