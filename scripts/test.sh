#!/usr/bin/env bash
# Installs the dependencies, builds (Release, -Werror) and runs the whole test suite with ctest.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
bash scripts/build.sh build
cd build
ctest --output-on-failure -j"$(nproc)" --timeout 600
