#!/usr/bin/env bash
# One line per set-up stage: run a command with its output in build/logs/NAME.log, then
# say how it went.  The compiler's and pip's chatter stays in the log; on failure the
# log's tail is printed, so nothing is hidden when something breaks.
#     packaging/stage.sh NAME COMMAND [ARG ...]    (NAME: one word, the log's name)
set -u
name=$1; shift
mkdir -p build/logs
log=build/logs/$name.log
start=$(date +%s)
if "$@" >"$log" 2>&1; then
  # a stage's own summary lines (packaging/build_core.py and setup.py say what they built)
  summary=$(grep -E '^pancoat( build)?: ' "$log" | tail -n 2 | paste -s -d ';' - | sed 's/;/; /g')
  echo "pancoat setup: $name done in $(( $(date +%s) - start )) s${summary:+: $summary} (log: $log)"
else
  status=$?
  echo "pancoat setup: $name FAILED (exit $status); the last lines of $log:" >&2
  tail -n 40 "$log" >&2
  exit "$status"
fi
