#!/usr/bin/env bash
# The last lines of `make test`: everything that was skipped rather than run,
# so a partial run is never read as a full pass. $1: the skip file the Python
# suite appended to (absent: nothing skipped there). Nextest's ignored tests
# are the Rust cases whose prerequisites were missing at build time (each
# says why in `cargo nextest list --run-ignored only`).
set -uo pipefail
skips="${1:?usage: test-skips.sh SKIP_FILE}"
rust="$(${CARGO:-cargo} nextest list --workspace --run-ignored only --message-format oneline 2>/dev/null | sed 's/^/SKIPPED rust (ignored at build time) /')"
py="$(cat "$skips" 2>/dev/null)"
n=$(printf '%s\n%s\n' "$rust" "$py" | grep -c '^SKIPPED')
echo
if [ "$n" -eq 0 ]; then
  echo "make test: nothing skipped"
else
  echo "make test: $n SKIPPED (not run, not passed):"
  [ -n "$rust" ] && echo "$rust"
  [ -n "$py" ] && echo "$py"
  echo "make test: $n SKIPPED, see above"
fi
exit 0
