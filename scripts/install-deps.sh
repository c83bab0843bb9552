#!/usr/bin/env bash
# Installs every Debian package mvhr needs to build, test and benchmark. Idempotent; runs as root or via sudo.
#   scripts/install-deps.sh            build + test dependencies
#   scripts/install-deps.sh --bench    also the reference-benchmark packages (PyTorch on CPU, OpenBLAS)
set -euo pipefail

packages=(
  build-essential cmake ninja-build pkg-config git clang-format
  libeigen3-dev libomp-dev
  libopencv-dev libopenexr-dev libceres-dev libyaml-cpp-dev nlohmann-json3-dev zlib1g-dev
  libgtest-dev libgmock-dev libbenchmark-dev
  libopenmpi-dev openmpi-bin  # data-parallel runs (mpirun -np N mvhr train ...) and their tests
  python3-numpy  # tests read real np.savez / np.savez_compressed files
  python3-scipy  # scripts/smpl_to_npz.py densifies the sparse J_regressor of official SMPL files (and its test)
  python3-opencv  # scripts/convert_{egohumans,ocmotion}.py: fisheye undistortion, image I/O (and tests/scripts)
  python3-yaml  # scripts/convert_egohumans.py reads the official sequence configs
  clang libclang-rt-dev  # scripts/fuzz.sh and scripts/sanitize.sh: libFuzzer, clang's ASan/UBSan runtimes
  libjs-three  # mvhr view and mvhr infer's viewer.html inline three.js from /usr/share/javascript/three
  chromium chromium-driver  # the viewer's browser tests (tests/browser) and scripts/bench_viewer.py, headless
)
if [[ "${1:-}" == "--bench" ]]; then
  packages+=(python3-torch libopenblas0-pthread)
fi

if [[ $(id -u) -eq 0 ]]; then
  SUDO=()
elif command -v sudo >/dev/null 2>&1; then
  SUDO=(sudo)
else
  echo "install-deps.sh: need root or sudo to install: ${packages[*]}" >&2
  exit 2
fi

missing=()
for p in "${packages[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if [[ ${#missing[@]} -eq 0 ]]; then
  echo "install-deps.sh: all ${#packages[@]} packages already installed"
  exit 0
fi

echo "install-deps.sh: installing ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
"${SUDO[@]}" apt-get update -qq
"${SUDO[@]}" apt-get install -y -qq --no-install-recommends "${missing[@]}"
