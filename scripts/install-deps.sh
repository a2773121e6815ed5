#!/usr/bin/env bash
# Installs the Debian packages Tandem needs, only those missing (idempotent).
# Uses sudo when not root.
set -euo pipefail
need=()
have() { dpkg-query -W -f='${Status}' "$1" 2>/dev/null | grep -q "install ok installed"; }
# build: a C toolchain for -sys crates; tests: python3 with venv for the
# independent client; fonts-dejavu-core for the labels of plots; iproute2 (ip netns)
# for the link emulation and the python-can peer test.
# media: GStreamer 1.22 headers for the bindings, the plugins the camera,
# microphone and decoder pipelines use (x264/vpx/opus encoders, libav
# decoders, RTP depayloaders), and xvfb for the tower window test.
# perception: pcl-tools (PCL 1.13's `pcl_cluster_extraction`), the reference
# the Euclidean clustering is compared with and timed against.
for p in build-essential pkg-config python3 python3-venv python3-pip fonts-dejavu-core iproute2 \
  libgstreamer1.0-dev libgstreamer-plugins-base1.0-dev gstreamer1.0-plugins-base \
  gstreamer1.0-plugins-good gstreamer1.0-plugins-bad gstreamer1.0-plugins-ugly \
  gstreamer1.0-libav gstreamer1.0-x gstreamer1.0-tools xvfb pcl-tools; do
  have "$p" || need+=("$p")
done
# A Python from elsewhere (pyenv) that can create virtualenvs (ensurepip) is fine
# too; Debian's python3 without python3-venv has the venv module but no ensurepip.
if [ ${#need[@]} -gt 0 ] && command -v python3 >/dev/null && python3 -c "import ensurepip, venv" >/dev/null 2>&1; then
  filtered=()
  for p in "${need[@]}"; do
    case "$p" in python3|python3-venv|python3-pip) ;; *) filtered+=("$p") ;; esac
  done
  need=("${filtered[@]+"${filtered[@]}"}")
fi
if command -v gcc >/dev/null && command -v make >/dev/null && command -v pkg-config >/dev/null; then
  filtered=()
  for p in "${need[@]+"${need[@]}"}"; do
    case "$p" in build-essential|pkg-config) ;; *) filtered+=("$p") ;; esac
  done
  need=("${filtered[@]+"${filtered[@]}"}")
fi
if [ ${#need[@]} -gt 0 ]; then
  sudo=""
  [ "$(id -u)" -eq 0 ] || sudo="sudo"
  echo "installing Debian packages: ${need[*]}"
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq "${need[@]}"
fi
if ! cargo nextest --version >/dev/null 2>&1; then
  echo "installing cargo-nextest"
  cargo install --locked cargo-nextest
fi
