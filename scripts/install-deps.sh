#!/usr/bin/env bash
# Installs every Debian package mgps needs to build, test and run its demo.
# Idempotent: when everything is present it only checks (no apt-get update, no network).
set -euo pipefail

PACKAGES=(
  build-essential cmake pkg-config
  libeigen3-dev            # geometry, PCA
  libopencv-dev            # SIFT, image I/O, RANSAC helpers
  libceres-dev             # bundle optimization (brings glog, gflags)
  libsuitesparse-dev       # SPARSE_NORMAL_CHOLESKY for Ceres
  libflann-dev liblz4-dev libhdf5-dev  # kd-trees for the database (flann.pc requires lz4 and hdf5)
  libopenimageio-dev openimageio-tools  # tiled pyramidal TIFF mosaics (its CMake config needs the tools)
  libdeflate-dev           # inflate for the fast PNG frame reader
  libgeographiclib-dev     # georeferencing (LocalCartesian)
  nlohmann-json3-dev       # capture.json, report.json
  libgtest-dev libgmock-dev  # tests
  libbenchmark-dev         # benchmarks
  gnuplot-nox              # report plots
  slurm-wlm munge          # scripts/slurm/ (mapping as Slurm job arrays) and its one-node cluster test
)

missing=()
for p in "${PACKAGES[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if [ ${#missing[@]} -eq 0 ]; then
  echo "install-deps: all ${#PACKAGES[@]} packages present"
  exit 0
fi

SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
echo "install-deps: installing ${missing[*]}"
$SUDO apt-get update
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y --no-install-recommends "${missing[@]}"
echo "install-deps: done"
