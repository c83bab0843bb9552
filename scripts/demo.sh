#!/usr/bin/env bash
# Installs the dependencies, builds (Release) and runs the demo of what mvhr can do so far.
#
# So far (the foundation): the tape-based autodiff engine, the geometry module, configs, checkpoints and the
# command line. The demo fits a neural human-occupancy field to a posed stick-figure body (mvhr fit), kills and
# resumes nothing — it simply trains, evaluates held-out precision/recall/F1 and writes runs/fit_demo/; then it
# times the autodiff benchmark cases once. The end-to-end reconstruction demo replaces this when stage 1 lands.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
bash scripts/build.sh build
rm -rf runs/fit_demo
echo "== mvhr fit --config configs/fit_demo.yaml =="
./build/mvhr fit --config configs/fit_demo.yaml
echo
echo "== outputs in runs/fit_demo/ =="
ls -l runs/fit_demo
echo
echo "== mvhr bench autodiff (one quick pass; see README for the full comparison) =="
./build/mvhr bench autodiff --reps 3 --warmup 1 --out runs/fit_demo/bench_autodiff.json >/dev/null
python3 -c 'import json,sys; [print(f"{r[\"name\"]:28s} {r[\"median_ms\"]:9.2f} ms") for r in json.load(open("runs/fit_demo/bench_autodiff.json"))["results"]]' 2>/dev/null ||
  cat runs/fit_demo/bench_autodiff.json
