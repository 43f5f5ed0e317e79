# Sourced by the GPU scripts (gpu_compare.sh, gpu_train.sh, gpu_runs.sh): a carried archive (.tgz) unpacked into a
# folder of its own on the lent machine, named by the archive's checksum (<name>-<cksum>), so two archives in one
# visit never mix (the table's clips, then the shipped ones; a rebuilt src.tgz) and the same one is unpacked once.
#   archive_folder ARCHIVE ROOT [WHAT]   prints ROOT/<name>-<cksum>; WHAT names the archive in the error
#   motions_folder ARCHIVE               a motion archive, under MOTIONS_ROOT (/tmp/motions)
archive_folder() {
  local archive=$1 root=$2 what=${3:-archive} sum dir
  [ -f "$archive" ] || { echo "gpu_archives: no $what $archive (carry it)" >&2; return 1; }
  sum=$(cksum < "$archive" | cut -d' ' -f1)
  dir=$root/$(basename "$archive" .tgz)-$sum
  if [ ! -d "$dir" ]; then
    rm -rf "$dir.part" && mkdir -p "$dir.part" && tar -C "$dir.part" -xzf "$archive" && mv "$dir.part" "$dir"
  fi
  echo "$dir"
}

motions_folder() { archive_folder "$1" "${MOTIONS_ROOT:-/tmp/motions}" "motion archive"; }
