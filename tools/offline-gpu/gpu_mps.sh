# Sourced by the GPU scripts (tools/offline-gpu/gpu_compare.sh, gpu_sweep.sh): with MPS=1, the training processes that
# follow share the GPU through CUDA MPS (one server, instead of time slices), if the machine has
# nvidia-cuda-mps-control; the daemon is stopped when the script exits.
if [ "${MPS:-0}" = 1 ]; then
  if command -v nvidia-cuda-mps-control >/dev/null; then
    export CUDA_MPS_PIPE_DIRECTORY=/tmp/mps-pipe CUDA_MPS_LOG_DIRECTORY=/tmp/mps-log
    mkdir -p "$CUDA_MPS_PIPE_DIRECTORY" "$CUDA_MPS_LOG_DIRECTORY"
    nvidia-cuda-mps-control -d && echo "CUDA MPS on"
    trap 'echo quit | nvidia-cuda-mps-control' EXIT
  else
    echo "no nvidia-cuda-mps-control on this machine: the runs share the GPU without MPS"
  fi
fi
