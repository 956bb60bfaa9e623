#!/usr/bin/env bash
# A soak: the simulated set (500 Hz, variable mode against dynreg-sim-rc8), registered and
# armed on a moving profile, for N minutes; then per window the loss and the end-to-end lag
# (`dynreg lag --window`, from the recording), and the RSS and open file descriptors of every
# process of the set at the start, every --every-s seconds and at the end.
#
#   scripts/soak.sh --minutes N [--out DIR] [--profile NAME (default sinusoid)]
#                   [--config FILE] [--window-s S (default 300)] [--every-s S (default 300)]
#                   [--stall AT_S:MS[:set]]...
#
# --stall AT_S:MS stops the acquisition (SIGSTOP) for MS milliseconds AT_S seconds into the soak,
# as a host stall would; `:set` stops every process of the set at once instead (but the
# simulated controller, which stands for the robot's own computer). A stall shorter
# than `[safety] fault_after_ms` must end in a hold and then tracking again, without an operator
# (docs/gate.md); the report says how long the gate took to track again after each one.
#
# The binaries and the configuration are copied into DIR/bin and DIR/config first, so that a
# rebuild or an edit in the working tree meanwhile cannot change the set under the soak.
# DIR (default runs/soak-<time>) holds the run folder (logs/, pids/, events.log, recording
# segments), procs.tsv (one line per process per snapshot), load.tsv, commit.txt, lag.txt and
# lag.json (the windowed report) and soak.txt (the final tables).
# DYNREG_NO_BUILD=1 uses target/$DYNREG_PROFILE (default release) as it is; CARGO_TARGET_DIR is
# honoured.
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/lib.sh

minutes=""
out=""
profile=sinusoid   # periodic for ever, slower than the gate's motion limits: the set keeps tracking
config=config/dynreg.toml
window_s=300
every_s=300
stalls=()
while [ $# -gt 0 ]; do
  case "$1" in
    --minutes) minutes=$2; shift 2 ;;
    --out) out=$2; shift 2 ;;
    --profile) profile=$2; shift 2 ;;
    --config) config=$2; shift 2 ;;
    --window-s) window_s=$2; shift 2 ;;
    --every-s) every_s=$2; shift 2 ;;
    --stall) stalls+=("$2"); shift 2 ;;
    -h|--help) sed -n '2,21p' "$0"; exit 0 ;;
    *) echo "soak.sh: unknown option $1" >&2; exit 2 ;;
  esac
done
case "$minutes" in ''|*[!0-9.]*) echo "soak.sh: --minutes N is required (a number)" >&2; exit 2 ;; esac
seconds=$(awk -v m="$minutes" 'BEGIN { printf "%d", m * 60 }')
[ "$seconds" -gt 0 ] || { echo "soak.sh: --minutes must be positive" >&2; exit 2; }
for st in "${stalls[@]}"; do
  case "$st" in
    [0-9]*:[0-9]*|[0-9]*:[0-9]*:set) ;;
    *) echo "soak.sh: --stall AT_S:MS[:set], not $st" >&2; exit 2 ;;
  esac
  at=${st%%:*}
  [ "$at" -lt "$seconds" ] || { echo "soak.sh: --stall $st: $at s is past the soak's end" >&2; exit 2; }
done

[ -n "$out" ] || out="runs/soak-$(run_stamp)"
refuse_used_run_folder soak.sh "$out"
mkdir -p "$out"
out=$(cd "$out" && pwd)
instance="soak$$"
export DYNREG_INSTANCE=$instance

build=${DYNREG_PROFILE:-release}
[ -n "${DYNREG_NO_BUILD:-}" ] || echo "== building ($build)"
build_bins
echo "== copying the binaries and the configuration into $out"
mkdir -p "$out/bin"
# The set's binaries, as the process plan names them.
for b in $(plan_binaries "$bin/dynreg" --config "$config" --output variable); do
  cp "$bin/$b" "$out/bin/$b"
done
bin=$out/bin
rm -rf "$out/config"
cp -r "$(dirname "$config")" "$out/config"
config=$out/config/$(basename "$config")
{
  echo "commit $(git rev-parse HEAD 2>/dev/null || echo unknown)"
  git status --short --untracked-files=no 2>/dev/null | sed 's/^/modified /'
  echo "profile $build; dynreg lag --window $window_s; snapshots every $every_s s"
} >"$out/commit.txt"

printf 'utc\telapsed_s\tlabel\tprocess\tpid\trss_kb\tfds\n' >"$out/procs.tsv"
printf 'utc\telapsed_s\tlabel\tload1\tload5\tload15\n' >"$out/load.tsv"
t0=$(date +%s)
# One line per process of the set: the supervisor and every stage its pids/ files name.
snapshot() {
  local label=$1 now elapsed f name pid rss fds
  now=$(date -u +%H:%M:%S)
  elapsed=$(( $(date +%s) - t0 ))
  for f in "$sup_pid" "$pids"/*.pid; do
    [ -f "$f" ] || continue
    name=$(basename "$f" .pid)
    pid=$(cat "$f" 2>/dev/null || true)
    rss=-; fds=-
    if [ -n "$pid" ] && [ -r "/proc/$pid/status" ]; then
      rss=$(awk '/^VmRSS:/ { print $2 }' "/proc/$pid/status" 2>/dev/null || echo -)
      fds=$(find "/proc/$pid/fd" -mindepth 1 -maxdepth 1 2>/dev/null | wc -l)
    fi
    printf '%s\t%s\t%s\t%s\t%s\t%s\t%s\n' "$now" "$elapsed" "$label" "$name" "$pid" "${rss:--}" "$fds" \
      >>"$out/procs.tsv"
  done
  read -r l1 l5 l15 _ </proc/loadavg
  printf '%s\t%s\t%s\t%s\t%s\t%s\n' "$now" "$elapsed" "$label" "$l1" "$l5" "$l15" >>"$out/load.tsv"
}

# report_window LABEL ELAPSED: one line as a window closes: how far the soak is, the loss and
# the end-to-end lag of the window that just closed (`dynreg lag --window`, read from the
# recording so far) and the set's resident memory at this snapshot.
report_window() {
  local label=$1 elapsed=$2 rss window
  rss=$(awk -F'\t' -v l="$label" '$3 == l && $6 ~ /^[0-9]+$/ { s += $6 } END { printf "%d", s / 1024 }' "$out/procs.tsv")
  window=$("$bin/dynreg" lag --window "$every_s" --json "$out" 2>/dev/null | python3 -c '
import json, sys
rows = (json.load(sys.stdin).get("windows") or {}).get("rows") or []
closed = rows[:-1] if len(rows) > 1 else rows
if not closed:
    print("no window closed yet")
else:
    r = closed[-1]
    e = r["e2e_us"]
    f = lambda v: "-" if v is None else "%.0f" % v
    print("window %.0f-%.0f s: %d samples, loss %d, held %d, superseded %d, e2e p50 %s / p99 %s / max %s us"
          % (r["start_s"], r["end_s"], r["samples"], r["loss"], r["held"], r.get("superseded", 0),
             f(e["p50"]), f(e["p99"]), f(e["max"])))
' 2>/dev/null || echo "window: the recording could not be read yet")
  echo "soak: $(awk -v e="$elapsed" -v t="$seconds" 'BEGIN { printf "%d of %d s (%d%%)", e, t, 100 * e / t }'): $window; RSS $rss MiB"
}

# The run folder's files, as its layout names them.
sup_pid=$(plan_file "$bin/dynreg" supervisor_pid --config "$config" --run "$out")
pids=$(plan_file "$bin/dynreg" pids --config "$config" --run "$out")
events=$(plan_file "$bin/dynreg" events --config "$config" --run "$out")
recording=$(plan_file "$bin/dynreg" recording --config "$config" --run "$out")
sup_log=$(plan_file "$bin/dynreg" supervisor_log --config "$config" --run "$out")

# gate_state: the gate's state as `dynreg status` reports it (`tracking`, `holding`, ...).
gate_state() {
  "$bin/dynreg" status --instance "$instance" --json 2>/dev/null | python3 -c '
import json, sys
for s in json.load(sys.stdin)["stages"]:
    if s["stage"] == "safety":
        print((s["state"] or "-").split(" ")[0])
' 2>/dev/null || echo "-"
}

# stall SPEC: stop the acquisition (or, with :set, every process of the set) for MS ms, then
# report how long the gate took to track again (polled every 20 ms, for up to 30 s).
stall() {
  local spec=$1 ms who victims f pid t_cont t_back state
  ms=${spec#*:}; who=acquisition
  case "$ms" in *:set) ms=${ms%:set}; who=set ;; esac
  victims=()
  if [ "$who" = set ]; then
    # The simulated controller stands for the robot's own computer: it does not stall with
    # the cell PC.
    for f in "$pids"/*.pid; do
      [ "$(basename "$f")" != sim-rc8.pid ] || continue
      pid=$(cat "$f" 2>/dev/null || true); [ -n "$pid" ] && victims+=("$pid")
    done
  else
    victims+=("$(cat "$pids/acquisition.pid")")
  fi
  state=-; held=-
  # The stop and its end are timed by a real-time shell: this script and its status polls
  # run normally scheduled, and on a loaded host they could stretch the stall past the
  # watchdog's and the gate's bounds (a 600 ms stall once lasted over a second that way).
  local stamps="$out/.stall-$$-$RANDOM" timer t_stop t_cont
  local rt=(chrt -f 60)
  "${rt[@]}" true 2>/dev/null || rt=()
  "${rt[@]}" sh -c 'date +%s%N > "$0.stop"; s=$1; shift; kill -STOP "$@"; sleep "$s"; kill -CONT "$@"; date +%s%N > "$0.cont"' \
    "$stamps" "$(awk -v n="$ms" 'BEGIN { printf "%.3f", n / 1000 }')" "${victims[@]}" &
  timer=$!
  # During the stall (the gate runs unless the whole set is stopped): its heartbeats, ~10 Hz.
  while kill -0 "$timer" 2>/dev/null; do
    [ "$who" = set ] && break
    state=$(gate_state)
    [ "$state" = tracking ] || [ "$state" = - ] || { held=$state; break; }
    sleep 0.02
  done
  wait "$timer" || true
  t_stop=$(cat "$stamps.stop" 2>/dev/null || echo 0)
  t_cont=$(cat "$stamps.cont" 2>/dev/null || date +%s%N)
  rm -f "$stamps.stop" "$stamps.cont"
  # After it: the hold, if not seen yet (a heartbeat sent before the stall may still say
  # tracking), then tracking again.
  while [ "$held" = - ] && [ $(( $(date +%s%N) - t_cont )) -lt 2000000000 ]; do
    state=$(gate_state)
    [ "$state" = tracking ] || [ "$state" = - ] || { held=$state; break; }
    sleep 0.02
  done
  while [ $(( $(date +%s%N) - t_cont )) -lt 30000000000 ]; do
    state=$(gate_state)
    [ "$state" = tracking ] && break
    sleep 0.02
  done
  t_back=$(date +%s%N)
  local what="stall ($who stopped $ms ms, measured $(( (t_cont - t_stop) / 1000000 )) ms, at t+$(( t_stop / 1000000000 - t0 ))s)"
  if [ "$held" = - ]; then
    echo "soak: $what: no heartbeat showed a hold; the gate is $state" | tee -a "$out/stalls.txt"
  elif [ "$state" = tracking ]; then
    echo "soak: $what: the gate was $held, and tracks again $(( (t_back - t_cont) / 1000000 )) ms after it" | tee -a "$out/stalls.txt"
  else
    echo "soak: $what: the gate was $held, and is $state 30 s after it" | tee -a "$out/stalls.txt"
  fi
}

stop() { "$bin/dynreg" down --run "$out" >/dev/null 2>&1 || true; }
trap stop EXIT

echo "== starting the set (instance $instance, run folder $out)"
nohup "$bin/dynreg" up --config "$config" --instance "$instance" --run "$out" --bin-dir "$bin" \
  --output variable --record "$recording" -- --source sim --profile "$profile" \
  >"$sup_log" 2>&1 &
sup=$!
stages=$("$bin/dynreg" up --dry-run --config "$config" --instance "$instance" --output variable --heartbeats)
up=""
for _ in $(seq 1 150); do
  kill -0 "$sup" 2>/dev/null || break
  if "$bin/dynreg" status --instance "$instance" --wait-for "$stages" --timeout-s 0 >/dev/null 2>&1; then
    up=yes; break
  fi
  sleep 0.2
done
[ -n "$up" ] || { echo "soak.sh: the set did not come up; see $sup_log:" >&2; tail -n 20 "$sup_log" >&2; exit 1; }

echo "== registering and arming"
register_and_arm "$bin"

echo "== soaking for $minutes min ($(date -u +%H:%M:%S) UTC; snapshots every $every_s s)"
t0=$(date +%s)
snapshot start
end=$(( t0 + seconds ))
next=$(( t0 + every_s ))
# Each stall runs on its own, so a slow window report never delays one.
stallers=()
for st in "${stalls[@]}"; do
  ( sleep $(( t0 + ${st%%:*} - $(date +%s) )); stall "$st" ) &
  stallers+=($!)
done
while :; do
  now=$(date +%s)
  [ "$now" -lt "$end" ] || break
  if ! kill -0 "$sup" 2>/dev/null; then
    echo "soak.sh: dynreg up exited during the soak (see $events)" >&2
    kill "${stallers[@]}" 2>/dev/null || true
    break
  fi
  wake=$(( next < end ? next : end ))
  sleep $(( wake - now > 0 ? wake - now : 1 ))
  if [ "$(date +%s)" -ge "$next" ] && [ "$(date +%s)" -lt "$end" ]; then
    el=$(( $(date +%s) - t0 ))
    snapshot "t+${el}s"
    report_window "t+${el}s" "$el"
    next=$(( next + every_s ))
  fi
done
for p in "${stallers[@]}"; do wait "$p" || true; done
snapshot end
"$bin/dynreg" status >"$out/status-end.txt" 2>&1 || true

echo "== stopping"
"$bin/dynreg" down --run "$out"
trap - EXIT

echo "== report"
"$bin/dynreg" lag --window "$window_s" "$out" >"$out/lag.txt"
"$bin/dynreg" lag --window "$window_s" --json "$out" >"$out/lag.json"
restarts=$(grep -c 'restart' "$events" 2>/dev/null || true)
{
  echo "soak: $minutes min, $(head -n 1 "$out/commit.txt"), profile $profile, output variable, run folder $out"
  echo
  echo "(window 0 starts at the recording's first sample: the set's start, a few seconds before arming)"
  sed -n '/^per .* window/,/^note:/p' "$out/lag.txt" | grep -v '^note:'
  echo "whole run:"
  sed -n '/^lag (µs)/,/^end-to-end/p;/^lost /p;/^unrecorded/p;/^jitter/p;/^deadline/p' "$out/lag.txt"
  echo
  echo "process        pid (start/end)         RSS kB start -> end       fds start -> end"
  awk -F'\t' 'NR > 1 && ($3 == "start" || $3 == "end") {
      k = $4; if (!(k in seen)) { seen[k] = 1; order[++n] = k }
      if ($3 == "start") { ps[k] = $5; rs[k] = $6; fs[k] = $7 } else { pe[k] = $5; re[k] = $6; fe[k] = $7 }
    }
    END { for (i = 1; i <= n; i++) { k = order[i]
      printf "%-14s %-23s %8s -> %-10s %6s -> %s\n", k, ps[k] "/" pe[k], rs[k], re[k], fs[k], fe[k] } }' \
    "$out/procs.tsv"
  echo
  echo "every snapshot (RSS kB / fds per process; load average 1/5/15 min):"
  awk -F'\t' 'FNR == 1 { next }
    FILENAME ~ /load/ { load[$3] = $4 " " $5 " " $6; next }
    { if (!($3 in seen)) { seen[$3] = 1; order[++n] = $3 } row[$3] = row[$3] sprintf("  %s %s/%s", $4, $6, $7) }
    END { for (i = 1; i <= n; i++) printf "%-7s load %s |%s\n", order[i], load[order[i]], row[order[i]] }' \
    "$out/load.tsv" "$out/procs.tsv"
  echo
  echo "supervisor events mentioning a restart: ${restarts:-0} (see $events)"
  [ ! -f "$out/stalls.txt" ] || { echo; cat "$out/stalls.txt"; }
  echo "the gate at the end: $(grep -m1 '^ *safety' "$out/status-end.txt" 2>/dev/null || echo unknown)"
} | tee "$out/soak.txt"
