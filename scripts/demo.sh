#!/usr/bin/env bash
# Installs the dependencies, builds (Release) and runs the method end to end on generated data:
#   1. mvhr synth  — a 100-scene synthetic multi-view multi-person dataset with a simulated backbone (data/demo/)
#   2. mvhr train  — the pipeline config: stage 1 (tokens → Gaussians + human confidence), stage 2 (instance
#                    embeddings, association), stage 3 (SMPL regression), each evaluated on the test split
#   3. mvhr infer  — feed-forward inference of the trained model on the test split, then mvhr eval
#   4. mvhr report — the paper's tables and the training plots over the three stage runs (runs/demo_report/)
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
# Only the mvhr program: the tests and benchmarks are built by scripts/test.sh.
cmake -S . -B build -DCMAKE_BUILD_TYPE=Release >/dev/null
cmake --build build -j"$(nproc)" --target mvhr
start=$(date +%s)
echo "== mvhr synth --config configs/demo/synth.yaml --out data/demo =="
rm -rf data/demo  # generated again (about 10 s): a folder from an older demo config would be refused
./build/mvhr synth --config configs/demo/synth.yaml --out data/demo
echo
echo "== mvhr train --config configs/demo/pipeline.yaml (stages 1, 2, 3) =="
rm -rf runs/demo runs/demo_stage2 runs/demo_stage3 runs/demo_infer
./build/mvhr train --config configs/demo/pipeline.yaml
echo
echo "== mvhr infer (test split) + mvhr eval =="
./build/mvhr infer --config runs/demo_stage3/config.yaml --checkpoint runs/demo_stage3/checkpoint.ckpt \
  --dataset data/demo --split test --out runs/demo_infer
./build/mvhr eval --pred runs/demo_infer --gt data/demo --out runs/demo_infer/metrics.json > /dev/null
# One page over every test scene, against the ground truth, in the frame eval scores in.
./build/mvhr view runs/demo_infer --gt data/demo --model data/demo/test_body.npz --out runs/demo_infer/viewer.html
echo
echo "== runs/demo/human_confidence.md (stage 1, test split) =="
cat runs/demo/human_confidence.md
echo
echo "== runs/demo_stage2/association.md (stage 2, test split) =="
cat runs/demo_stage2/association.md
echo
echo "== runs/demo_stage3/metrics.md (stage 3, test split) =="
cat runs/demo_stage3/metrics.md
echo
echo "== mvhr report (the paper's tables and the training plots over the three runs) =="
./build/mvhr report --runs runs/demo --runs runs/demo_stage2 --runs runs/demo_stage3 --out runs/demo_report/report.md
echo
echo "demo done in $(($(date +%s) - start)) s after the build; reports: runs/demo_report/report.md (tables, plots)," \
  "runs/demo/report.md," \
  "runs/demo_stage2/association.md, runs/demo_stage3/metrics.md; predictions with meshes and overlays:" \
  "runs/demo_infer/<scene>/"
echo "3D view (open in a browser): file://$PWD/runs/demo_infer/viewer.html — every test scene with its ground truth;" \
  "runs/demo_infer/<scene>/viewer.html holds one scene"
