#!/usr/bin/env bash
# Runs the 5g-good and handover cases of the degradation suite RUNS times
# each (the real binaries in their namespaces, cameras streaming) and prints,
# per run, the SafeStops and the largest command gaps at the sender and at
# arrival, then how many runs had no false SafeStop. Needs root, /dev/net/tun
# and ip netns. Usage: scripts/netem-repeat.sh [RUNS] (default 20) [tower
# overrides, e.g. station.command_executor=shared].
set -uo pipefail
runs="${1:-20}"
shift || true
tower_set=()
for o in "$@"; do tower_set+=(--tower-set "$o"); done
bin="${CARGO_TARGET_DIR:-/var/tmp/tandem-target}/${PROFILE_DIR:-release}/tandem-link"
[ -x "$bin" ] || { echo "missing $bin: build first (make netem-repeat does)"; exit 1; }
out="$(mktemp -d)"
declare -A clean=()
for i in $(seq 1 "$runs"); do
  for case in "5g-good 15" "handover 20"; do
    set -- $case
    if ! "$bin" --profile "$1" --duration-s "$2" --video "${tower_set[@]}" >"$out/$1-$i.log" 2>&1; then
      echo "run $i $1: tandem-link failed (see $out/$1-$i.log)"
      continue
    fi
    line=$(python3 - "$out/$1-$i.log" <<'PY'
import json, sys
rep = next(json.loads(l[7:]) for l in open(sys.argv[1]) if l.startswith("REPORT "))
v = rep["vehicle"]
end = v["duration_s"]
stops = [s for s in v["safe_stops"] if s["safe_stop_t_s"] < end - 0.3]
g = v["command_gaps"]
print(len(stops), f"safe_stops={len(stops)} send_gap_max_ms={g['send_max_ms']:.0f} "
      f"arrival_gap_max_ms={g['arrival_max_ms']:.0f} arrival_gaps_over_100ms={g['arrival_over_100ms']} "
      f"largest(t_s,arrival_ms,send_ms)={[(round(a),round(b),round(c)) for a,b,c in g['largest'][:3]]} "
      f"reasons={[s['reason'] for s in stops]}")
PY
)
    n=${line%% *}
    echo "run $i $1: ${line#* }"
    [ "$n" = "0" ] && clean[$1]=$(( ${clean[$1]:-0} + 1 ))
  done
done
echo "5g-good: ${clean[5g-good]:-0}/$runs runs without a false SafeStop"
echo "handover: ${clean[handover]:-0}/$runs runs without a false SafeStop"
echo "logs: $out"
