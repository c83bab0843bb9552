#!/usr/bin/env bash
# Builds the tests of the numeric modules (autodiff, geom, smpl, splat, fusion, contrastive), the parsers (util: npz
# and zip; scene: EXR, PNG, bundles, the generator), eval and the viewer's page with AddressSanitizer + UndefinedBehaviorSanitizer and
# runs them, then the stage tests that train, resume and infer end to end (test_train, filtered: the slow learning
# tests and the long stage-3 studies are left to the plain build). The tree is build-fuzz/ (clang, see
# scripts/build-fuzz.sh), which scripts/fuzz.sh shares: one sanitizer build serves both.
set -euo pipefail
cd "$(dirname "$0")/.."
tests=(test_util test_autodiff test_geom test_smpl test_splat test_fusion test_contrastive test_scene test_eval test_viewer test_train)
bash scripts/build-fuzz.sh "${tests[@]}"
export ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
export OMP_NUM_THREADS=2
export MVHR_SOURCE_DIR="$PWD"  # tests that run the project's scripts find them here (ctest sets it too)
for t in "${tests[@]}"; do
  if [[ $t == test_train ]]; then
    ./build-fuzz/test_train --gtest_filter='Stage1.*:Stage2*:Stage3.ResumedRun*:Stage3.EvaluationAndInferenceAgree:Stage3.Ablation*:Config*:ModelSpec*:RunRecord*:SweepPlan*:Trainer*:HumanEval*:PreparedCache.*:LoopScenes.*:InstanceMaps.*'
  else
    ./build-fuzz/"$t"
  fi
done
