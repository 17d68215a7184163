#!/bin/bash
# usage: queue.sh JOBFILE : each line "TREE LABEL SEED START [extra...]"; runs them one after another
while read -r line; do
  [ -z "$line" ] && continue
  /tmp/bisect-res/run.sh $line
done < "$1"
