#!/usr/bin/env bash
# The factory as N processes on one machine (or, with GNU parallel's --sshlogin, on several
# machines sharing the output folder): part I of N for I = 0..N-1, J at a time.
#   tools/cluster/parallel-build.sh CONFIG OUT N [J] [THREADS_PER_PART]
# Uses GNU parallel when it is installed, else a plain shell loop of background jobs. A part
# that fails is reported; rerunning the same command redoes only the unfinished shards.
set -euo pipefail
config="$1" out="$2" parts="$3" jobs="${4:-$3}" threads="${5:-}"
here="$(dirname "$0")"
if command -v parallel > /dev/null; then
  seq 0 $((parts - 1)) | parallel --jobs "$jobs" --halt never --line-buffer "$here/build-part.sh" "$config" "$out" {} "$parts" "$threads"
else
  failed=0
  for ((i = 0; i < parts; i++)); do
    while [ "$(jobs -rp | wc -l)" -ge "$jobs" ]; do wait -n || failed=1; done
    "$here/build-part.sh" "$config" "$out" "$i" "$parts" "$threads" &
  done
  while [ "$(jobs -rp | wc -l)" -gt 0 ]; do wait -n || failed=1; done
  [ "$failed" -eq 0 ] || { echo "some parts failed; rerun the same command to finish them" >&2; exit 1; }
fi
