#!/usr/bin/env bash
# Ray casting beside Intel Embree on the same work, in one sitting: `pcmf bench-render` (parry,
# obvhs' CWBVH and the 64-ray packets) and Open3D 0.20's RaycastingScene (tools/bench_open3d.py)
# on the built-in grid or a mesh, interleaved for a few rounds so that a busy host shows.
#
#   tools/bench-raycast.sh [--mesh FILE.ply|obj] [--threads 1,2] [--rounds 2]
#
# Open3D is put into the project's venv for this comparison only (once; it needs Debian's
# libusb-1.0-0, installed here when missing and run as root). Build first: cargo build --release.
set -euo pipefail
repo="$(cd "$(dirname "$0")/.." && pwd)"
mesh=() threads=1,2 rounds=2
while [ $# -gt 0 ]; do
    case $1 in
        --mesh) mesh=(--mesh "$2"); shift 2 ;;
        --threads) threads=$2; shift 2 ;;
        --rounds) rounds=$2; shift 2 ;;
        *) echo "bench-raycast: unknown argument $1" >&2; exit 2 ;;
    esac
done
py="$(bash "$repo/tools/setup-python.sh")"
if ! "$py" -c "import open3d" 2>/dev/null; then
    if ! ldconfig -p | grep -q libusb-1.0.so.0; then
        [ "$(id -u)" = 0 ] || { echo "bench-raycast: Open3D needs libusb-1.0-0 (apt-get install libusb-1.0-0)" >&2; exit 1; }
        apt-get install -y -q libusb-1.0-0 >&2
    fi
    echo "bench-raycast: installing open3d 0.20.0 into $(dirname "$(dirname "$py")") (once)" >&2
    "$py" -m pip install --quiet --disable-pip-version-check "open3d==0.20.0" >&2
fi
pcmf=${PCMF:-$repo/target/release/pcmf}
for r in $(seq "$rounds"); do
    echo "== round $r"
    "$pcmf" bench-render "${mesh[@]}" --threads "$threads"
    "$py" "$repo/tools/bench_open3d.py" "${mesh[@]}" --threads "$threads"
done
