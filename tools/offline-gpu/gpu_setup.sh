#!/usr/bin/env bash
# On the GPU machine (tools/offline-gpu/README.md): the project on top of the packed dependencies in /tmp/gpu-site.
#   bash tools/offline-gpu/gpu_setup.sh [TARGET]      # default /tmp/proj; another TARGET keeps another commit's code apart
# A TARGET other than /tmp/proj also gets the checkout's data/ beside the package (the shipped clips and policies).
set -eu
target=${1:-/tmp/proj}
export PYTHONPATH=/tmp/gpu-site
if [ ! -d "$target/crossloco" ]; then
  python3 -m pip install -q --no-deps --no-build-isolation --no-index --target "$target" . >/dev/null 2>&1 \
    || { echo "gpu_setup: project install failed"; exit 1; }
  [ "$target" = /tmp/proj ] || [ ! -d data ] || cp -r data "$target/"  # a code archive (src.tgz) has no data/
fi
echo "gpu_setup: crossloco in $target"
