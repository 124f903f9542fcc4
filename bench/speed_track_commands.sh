#!/bin/bash
# The whole `polycepta track MOT16-09` command, alternating: an older checkout (BEFORE, e.g. a
# `git worktree add --detach ../before 31f558c`) with its defaults, then this checkout without
# and with camera motion (`--tracker-config` {"camera_motion": "none"} / "sparse"; one of the
# two is this checkout's default). Prints wall time and CPU time (user + sys, all threads),
# seconds, and the load.
#   bash bench/speed_track_commands.sh ../before [ROUNDS]
# TRACK_OPTIONS (e.g. "--cue none") are added to every command.
# On a shared machine compare the two within one round; CPU time is the steadier.
set -u
HERE=$(cd "$(dirname "$0")/.." && pwd)
BEFORE=$(cd "$1" && pwd)
ROUNDS=${2:-4}
SEQ=${POLYCEPTA_DATA:-$HERE/../shared/data}/MOT16/train/MOT16-09
PY=${PYTHON:-python}
OFF=$(mktemp --suffix .json)
ON=$(mktemp --suffix .json)
echo '{"camera_motion": "none"}' > "$OFF"
echo '{"camera_motion": "sparse"}' > "$ON"
TIMEFORMAT="%R %U %S"
for i in $(seq "$ROUNDS"); do
  for v in old off on; do
    case $v in
      old) SRC=$BEFORE/src; OPT="";;
      off) SRC=$HERE/src; OPT="--tracker-config $OFF";;
      on) SRC=$HERE/src; OPT="--tracker-config $ON";;
    esac
    t=$( { time PYTHONPATH=$SRC $PY -m polycepta.cli track $SEQ ${TRACK_OPTIONS:-} $OPT --out "$(mktemp -d)" --quiet >/dev/null 2>&1; } 2>&1 )
    echo "$v $i $t $(cut -d' ' -f1 /proc/loadavg)"
  done
done
