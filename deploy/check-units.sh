#!/usr/bin/env bash
# check-units.sh: the systemd units of deploy/ checked as CI does (.ci/run):
# `systemd-analyze verify` on each (ExecStart pointed at the binaries built in BIN_DIR, since
# verify refuses a unit whose program does not exist) and `systemd-analyze security
# --offline=yes`, whose overall exposure must not be worse than deploy/exposure-baseline.txt.
# usage: deploy/check-units.sh [BIN_DIR]   (default target/debug)
set -euo pipefail
cd "$(dirname "$0")/.."
bin=$(realpath "${1:-target/debug}")
command -v systemd-analyze >/dev/null || { echo "check-units.sh: systemd-analyze missing (apt-get install systemd)" >&2; exit 1; }
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
status=0
while read -r unit baseline; do
  case $unit in ''|'#'*) continue ;; esac
  sed "s|/usr/local/bin/|$bin/|g" "deploy/$unit" >"$tmp/$unit"
  for exe in $(grep -o "$bin/[A-Za-z0-9_-]*" "$tmp/$unit" | sort -u); do
    [ -x "$exe" ] || { echo "check-units.sh: $exe not built" >&2; exit 1; }
  done
  if ! out=$(systemd-analyze verify "$tmp/$unit" 2>&1); then
    echo "FAIL $unit: systemd-analyze verify:"; echo "$out"; status=1
  elif [ -n "$out" ]; then
    echo "FAIL $unit: systemd-analyze verify warned:"; echo "$out"; status=1
  fi
  score=$(systemd-analyze security --offline=yes "$tmp/$unit" 2>/dev/null \
    | sed -n 's/.*Overall exposure level for [^:]*: \([0-9.]*\).*/\1/p')
  if [ -z "$score" ]; then
    echo "FAIL $unit: no exposure score"; status=1; continue
  fi
  if awk -v s="$score" -v b="$baseline" 'BEGIN { exit !(s > b) }'; then
    echo "FAIL $unit: exposure $score, worse than the baseline $baseline"; status=1
  else
    echo "ok   $unit: verify clean, exposure $score (baseline $baseline)"
  fi
done <deploy/exposure-baseline.txt
exit $status
