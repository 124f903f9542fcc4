#!/bin/bash
# The whole `polycepta track MOT16-09` command, alternating: an older checkout (BEFORE, e.g. a
# `git worktree add --detach ../before 31f558c`), this checkout, and this checkout with camera
# motion. Prints wall time and CPU time (user + sys, all threads), seconds, and the load.
#   bash bench/speed_track_commands.sh ../before [ROUNDS]
# On a shared machine compare the two within one round; CPU time is the steadier.
set -u
HERE=$(cd "$(dirname "$0")/.." && pwd)
BEFORE=$(cd "$1" && pwd)
ROUNDS=${2:-4}
SEQ=${POLYCEPTA_DATA:-$HERE/../shared/data}/MOT16/train/MOT16-09
PY=${PYTHON:-python}
CMC=$(mktemp --suffix .json)
echo '{"camera_motion": "sparse"}' > "$CMC"
TIMEFORMAT="%R %U %S"
for i in $(seq "$ROUNDS"); do
  for v in old new cmc; do
    case $v in
      old) SRC=$BEFORE/src; OPT="";;
      new) SRC=$HERE/src; OPT="";;
      cmc) SRC=$HERE/src; OPT="--tracker-config $CMC";;
    esac
    t=$( { time PYTHONPATH=$SRC $PY -m polycepta.cli track $SEQ $OPT --out "$(mktemp -d)" --quiet >/dev/null 2>&1; } 2>&1 )
    echo "$v $i $t $(cut -d' ' -f1 /proc/loadavg)"
  done
done
