#!/bin/bash
# usage: ab.sh OUT OLD_DIR SEEDS...: for each seed, main's default (OLD_DIR, its code by PYTHONPATH) and
# --chains 2, alternated (even seeds main first), both with --max-seconds 120; lines appended to OUT
out=$1; old=$2; shift 2
here=$(cd "$(dirname "$0")" && pwd)
for s in "$@"; do
  if (( s % 2 == 0 )); then order="main new"; else order="new main"; fi
  for arm in $order; do
    if [ $arm = main ]; then FLAGS="--max-seconds 120" "$here/run.sh" main "$old" "$out" "$s"
    else FLAGS="--chains 2 --max-seconds 120" "$here/run.sh" c2 /work/wt-polish "$out" "$s"; fi
  done
done
