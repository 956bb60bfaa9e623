#!/usr/bin/env bash
# The main job: start the simulated set, register, arm, run a motion profile, stop, and print
# the lag report computed from the recording.
#
#   scripts/demo.sh [--seconds N] [--out DIR] [--profile NAME (default slow-drift)] [--output null|variable|slave]
#                   [--config FILE] [--source sim|microscribe]
#
# --source microscribe reads an emulated MicroScribe (dynreg-microscribe-emu, moved by the same
# profile) over HCI on a pseudo-terminal instead of the simulated digitizer.
# Writes DIR/recording.mcap (default DIR: runs/demo-<time>), the run's logs beside it, the
# lag report (DIR/lag.json), plots (DIR/*.png) and this host's own wake-up lateness
# (DIR/host-jitter.json), the floor under every lag figure.
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/lib.sh

seconds=10
out=""
profile="slow-drift"   # moves, then stops at 10 s: the robot trails, then catches up (the paper's figures 10-12)
config=config/dynreg.toml
source=sim
extra=()
while [ $# -gt 0 ]; do
  case "$1" in
    --seconds) seconds=$2; shift 2 ;;
    --out) out=$2; shift 2 ;;
    --profile) profile=$2; shift 2 ;;
    --config) config=$2; shift 2 ;;
    --output) extra+=(--output "$2"); shift 2 ;;
    --source) source=$2; shift 2 ;;
    -h|--help) sed -n '2,13p' "$0"; exit 0 ;;
    *) echo "demo.sh: unknown option $1" >&2; exit 2 ;;
  esac
done
[ -n "$out" ] || out="runs/demo-$(run_stamp)"
refuse_used_run_folder demo.sh "$out"
mkdir -p "$out"
out=$(cd "$out" && pwd)
instance="demo$$"
export DYNREG_INSTANCE=$instance

echo "== building"
# DYNREG_PROFILE=debug uses the dev build; DYNREG_NO_BUILD=1 uses the binaries as they are
# (the system tests build them first).
build_bins
emu_pid=""
case "$source" in
  sim) acq=(--source sim --profile "$profile") ;;
  microscribe)
    # The emulated arm on a pty; --link keeps a stable path to it.
    "$bin/dynreg-microscribe-emu" --config "$config" --profile "$profile" --link "$out/microscribe" \
      >"$out/microscribe-emu.log" 2>&1 &
    emu_pid=$!
    for _ in $(seq 1 100); do [ -e "$out/microscribe" ] && break; sleep 0.1; done
    [ -e "$out/microscribe" ] || { echo "demo.sh: the MicroScribe emulator did not start (see $out/microscribe-emu.log)" >&2; exit 1; }
    acq=(--source microscribe --port "$out/microscribe") ;;
  *) echo "demo.sh: --source $source: expected sim or microscribe" >&2; exit 2 ;;
esac

stop() {
  "$bin/dynreg" down --run "$out" >/dev/null 2>&1 || true
  if [ -n "$emu_pid" ]; then kill "$emu_pid" 2>/dev/null || true; fi
}
trap stop EXIT

# The recording's path, as the run folder's layout names it.
recording=$(plan_file "$bin/dynreg" recording --config "$config" --run "$out")

echo "== starting the set (instance $instance, run folder $out)"
DYNREG_NO_BUILD=1 scripts/start.sh --config "$config" --instance "$instance" --run "$out" \
  --record "$recording" "${extra[@]}" -- "${acq[@]}"

echo "== registering and arming"
register_and_arm "$bin"

echo "== running for $seconds s"
sleep "$seconds"
"$bin/dynreg" status || true

echo "== stopping"
"$bin/dynreg" down --run "$out"
if [ -n "$emu_pid" ]; then kill "$emu_pid" 2>/dev/null || true; wait "$emu_pid" 2>/dev/null || true; fi
trap - EXIT

echo "== lag report ($recording)"
"$bin/dynreg" lag "$recording"
"$bin/dynreg" lag --json "$recording" >"$out/lag.json"
"$bin/dynreg" plot "$recording" --out "$out" || echo "demo.sh: plotting failed (the report above stands)"
echo "== this host's own wake-up lateness (a bare 2 ms sleeper, no dynreg running)"
"$bin/dynreg" host-jitter --seconds 3
"$bin/dynreg" host-jitter --seconds 1 --json >"$out/host-jitter.json"
echo "recording: $recording; report: $out/lag.json"
