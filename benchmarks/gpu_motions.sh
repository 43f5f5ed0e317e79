# Sourced by the GPU scripts (benchmarks/gpu_compare.sh, gpu_train.sh): `motions_folder ARCHIVE` unpacks a carried
# motion archive (.tgz) into a folder of its own on the lent machine and prints that folder. The folder is named by
# the archive's checksum, so two archives in one visit (the table's clips, then the shipped ones) never mix, and the
# same archive is unpacked once. MOTIONS_ROOT: where the folders go (/tmp/motions).
motions_folder() {
  local archive=$1 sum dir
  [ -f "$archive" ] || { echo "gpu_motions: no motion archive $archive (carry it)" >&2; return 1; }
  sum=$(cksum < "$archive" | cut -d' ' -f1)
  dir=${MOTIONS_ROOT:-/tmp/motions}/$(basename "$archive" .tgz)-$sum
  if [ ! -d "$dir" ]; then
    rm -rf "$dir.part" && mkdir -p "$dir.part" && tar -C "$dir.part" -xzf "$archive" && mv "$dir.part" "$dir"
  fi
  echo "$dir"
}
