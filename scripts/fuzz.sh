#!/usr/bin/env bash
# Runs the libFuzzer harnesses (tests/fuzz/fuzz_*.cc) for a bounded time each, from the kept corpus
# (tests/fuzz/corpus/<name>) and the regression inputs (tests/fuzz/regressions/<name>).
#   scripts/fuzz.sh [SECONDS] [NAME...]     default 30 s each, every harness
# Builds build-fuzz/ with clang (-fsanitize=fuzzer-no-link,address,undefined; scripts/sanitize.sh builds the same
# tree for the sanitizer tests). A harness fails on a crash, a leak, an escaped exception of the wrong kind (see
# tests/fuzz/fuzz_common.h), an input slower than 10 s, a single allocation above 512 MiB or a resident size above
# 2 GiB. Its input is then kept in build-fuzz/artifacts/; copy it into tests/fuzz/regressions/<name>/ once fixed,
# so that every build replays it (ctest -L fuzz). New coverage-increasing inputs go to build-fuzz/corpus/<name>
# (the kept corpus is not modified).
set -euo pipefail
cd "$(dirname "$0")/.."
seconds=${1:-30}
shift || true
bash scripts/build-fuzz.sh
names=("$@")
if [[ ${#names[@]} -eq 0 ]]; then
  for f in tests/fuzz/fuzz_*.cc; do n=$(basename "$f" .cc); names+=("${n#fuzz_}"); done
fi
mkdir -p build-fuzz/artifacts
# One harness per core at a time (each is a single process on one thread): the same time per harness, a fraction
# of the wall time.
jobs=${MVHR_FUZZ_JOBS:-$(nproc)}
run_one() {
  local n=$1 work=build-fuzz/corpus/$1
  mkdir -p "$work"
  local dirs=("$work")
  for kind in corpus regressions; do [[ -d tests/fuzz/$kind/$n ]] && dirs+=("tests/fuzz/$kind/$n"); done
  ASAN_OPTIONS=detect_leaks=1:allocator_may_return_null=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
    OMP_NUM_THREADS=1 ./build-fuzz/fuzz_"$n" -max_total_time="$seconds" -timeout=10 -rss_limit_mb=2048 \
    -malloc_limit_mb=512 -max_len=262144 -print_final_stats=1 -artifact_prefix=build-fuzz/artifacts/"$n"- \
    "${dirs[@]}" > build-fuzz/artifacts/"$n".log 2>&1
  echo $? > build-fuzz/artifacts/"$n".rc
}
for n in "${names[@]}"; do
  while [[ $(jobs -rp | wc -l) -ge $jobs ]]; do sleep 1; done
  echo "== fuzz_$n: ${seconds} s =="
  rm -f build-fuzz/artifacts/"$n".rc
  (set +e; run_one "$n") &
done
wait
failed=()
for n in "${names[@]}"; do
  if [[ "$(cat build-fuzz/artifacts/"$n".rc 2>/dev/null)" != 0 ]]; then
    failed+=("$n")
    echo "== fuzz_$n FAILED =="
    tail -40 build-fuzz/artifacts/"$n".log
  else
    echo "fuzz_$n: $(grep -E "stat::number_of_executed_units|stat::peak_rss_mb" build-fuzz/artifacts/"$n".log | tr '\n' ' ')"
  fi
done
if [[ ${#failed[@]} -gt 0 ]]; then
  echo "fuzz.sh: FAILED: ${failed[*]} (inputs in build-fuzz/artifacts/)" >&2
  exit 1
fi
echo "fuzz.sh: ${#names[@]} harnesses, ${seconds} s each (${jobs} at a time), no defect"
