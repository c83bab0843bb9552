#!/usr/bin/env bash
# Builds the tests of the numeric modules (autodiff, geom, smpl, splat, fusion, contrastive), the parsers (util: npz
# and zip; scene: EXR, PNG, bundles, the generator) and eval with AddressSanitizer + UndefinedBehaviorSanitizer and
# runs them, then the stage tests that train, resume and infer end to end (test_train, filtered: the slow learning
# tests and the long stage-3 studies are left to the plain build).
set -euo pipefail
cd "$(dirname "$0")/.."
# -O1 -g1: quicker to compile than RelWithDebInfo's -O2 -g, and line tables are all the stack traces need.
cmake -S . -B build-asan -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="-O1 -g1 -DNDEBUG" \
  -DMVHR_SANITIZE=ON -DMVHR_BUILD_BENCH=OFF >/dev/null
cmake --build build-asan -j"$(nproc)" --target test_util test_autodiff test_geom test_smpl test_splat test_fusion \
  test_contrastive test_scene test_eval test_train
export ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
export OMP_NUM_THREADS=2
export MVHR_SOURCE_DIR="$PWD"  # tests that run the project's scripts find them here (ctest sets it too)
./build-asan/test_util
./build-asan/test_autodiff
./build-asan/test_geom
./build-asan/test_smpl
./build-asan/test_splat
./build-asan/test_fusion
./build-asan/test_contrastive
./build-asan/test_scene
./build-asan/test_eval
./build-asan/test_train --gtest_filter='Stage1.*:Stage2*:Stage3.ResumedRun*:Stage3.EvaluationAndInferenceAgree:Stage3.Ablation*:Config*:ModelSpec*:RunRecord*:SweepPlan*:Trainer*:HumanEval*'
