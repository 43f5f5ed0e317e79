#!/usr/bin/env bash
# On the GPU machine (see README "GPU"): the project on top of the packed dependencies in /tmp/gpu-site.
set -eu
export PYTHONPATH=/tmp/gpu-site
if [ ! -d /tmp/proj/crossloco ]; then
  python3 -m pip install -q --no-deps --no-build-isolation --no-index --target /tmp/proj . >/dev/null 2>&1 \
    || { echo "gpu_setup: project install failed"; exit 1; }
fi
echo "gpu_setup: crossloco in /tmp/proj"
