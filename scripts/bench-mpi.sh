#!/usr/bin/env bash
# Data-parallel scaling on this machine: one stage trained by 1 rank and by 2 ranks (mpirun), one thread each, with
# the same global batch (1 rank × 2B scenes against 2 ranks × B): training scenes/s, the speed-up, and the peak RSS of
# every rank (from the run's log.jsonl).
# Usage: scripts/bench-mpi.sh CONFIG [STEPS] [B] [OUT_DIR] [key=value ...]
#   (a Release build with MPI in build/; the config's data.dir (and init_from) must exist)
set -euo pipefail
cd "$(dirname "$0")/.."
config=${1:?usage: scripts/bench-mpi.sh CONFIG [STEPS] [B] [OUT_DIR] [key=value ...]}
steps=${2:-100}
batch=${3:-2}
out=${4:-build/bench-mpi}
shift $(($# < 4 ? $# : 4))
mvhr=./build/mvhr
[[ -x $mvhr ]] || { echo "bench-mpi.sh: $mvhr not found: run scripts/build.sh first" >&2; exit 1; }
command -v mpirun >/dev/null || { echo "bench-mpi.sh: mpirun not found (Debian: openmpi-bin)" >&2; exit 1; }
as_root=()
[[ $(id -u) -eq 0 ]] && as_root=(--allow-run-as-root)
rm -rf "$out"
mkdir -p "$out"
common=(train.steps="$steps" train.log_every=10 train.checkpoint_every=0 train.threads=1 train.out_dir="$out"
  data.max_test_scenes=2 data.max_val_scenes=2 "$@")
"$mvhr" train --config "$config" name=np1 train.batch_size=$((2 * batch)) "${common[@]}" > "$out/np1.log" 2>&1
mpirun "${as_root[@]}" -np 2 --bind-to core "$mvhr" train --config "$config" name=np2 train.batch_size="$batch" \
  "${common[@]}" > "$out/np2.log" 2>&1
python3 - "$out" <<'PY'
import json, sys
out = sys.argv[1]
rows = {}
for name in ("np1", "np2"):
    recs = [json.loads(l) for l in open(f"{out}/{name}/log.jsonl")]
    rate = [r["scenes_per_s"] for r in recs if "scenes_per_s" in r][-1]
    rss = [r["peak_rss_mb_per_rank"] for r in recs if "peak_rss_mb_per_rank" in r][-1]
    rows[name] = (rate, rss)
print(f"{'ranks':<6} {'scenes/s':>10} {'peak RSS per rank (MB)':>24}")
for name, (rate, rss) in rows.items():
    print(f"{name[2:]:<6} {rate:>10.1f} {' '.join(f'{x:.0f}' for x in rss):>24}")
print(f"speed-up of 2 ranks: {rows['np2'][0] / rows['np1'][0]:.2f}x")
PY
