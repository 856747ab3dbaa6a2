#!/usr/bin/env bash
# The device machine gets a copy of the working tree (the tracked files plus the carried .whl/),
# limited to 64 MiB. The committed evaluations under results/ (39 MiB on 2026-12-24) and the wheels
# (27 MiB) no longer fit together, and a GPU call needs none of results/ but the inputs in KEEP.
#
#   bench/device_tree.sh hide       # before a device call: results/ moves to $ASIDE, KEEP stays
#   bench/device_tree.sh restore    # after it: results/ comes back as it was
#   bench/device_tree.sh status
#
# Everything moved is committed, so a session cut off between the two still has it in git
# (`git checkout -- results` brings it back); `restore` also works in a later shell.
set -euo pipefail
root=${DEVICE_TREE_ROOT:-$(cd "$(dirname "$0")/.." && pwd)}
aside=${ASIDE:-$root/../.jumpjax-results-aside}
KEEP=(cpu_quick_study/heldout_wide.csv)  # results/ files that the GPU scripts read (bench/gpu_sweep.sh MJX_TARGETS)
case "${1:-}" in
  hide)
    [ -e "$aside" ] && { echo "device_tree: $aside exists: results/ is already hidden (run restore)" >&2; exit 1; }
    [ -d "$root/results" ] || { echo "device_tree: no $root/results to hide" >&2; exit 1; }
    mv "$root/results" "$aside"
    for f in "${KEEP[@]}"; do
      [ -e "$aside/$f" ] && { mkdir -p "$(dirname "$root/results/$f")"; cp -p "$aside/$f" "$root/results/$f"; }
    done
    echo "device_tree: results/ moved to $aside; kept ${KEEP[*]}" ;;
  restore)
    [ -d "$aside" ] || { echo "device_tree: nothing hidden ($aside does not exist)" >&2; exit 1; }
    for f in "${KEEP[@]}"; do  # the kept copies go; anything else new under results/ is a mistake to look at
      [ -e "$root/results/$f" ] && cmp -s "$root/results/$f" "$aside/$f" && rm "$root/results/$f"
    done
    find "$root/results" -depth -type d -empty -delete 2>/dev/null || true
    [ -e "$root/results" ] && { echo "device_tree: $root/results has new files; move them, then restore again" >&2; exit 1; }
    mv "$aside" "$root/results"
    echo "device_tree: results/ restored" ;;
  status)
    if [ -d "$aside" ]; then echo "hidden in $aside"; else echo "not hidden"; fi ;;
  *) echo "usage: bench/device_tree.sh hide|restore|status" >&2; exit 2 ;;
esac
