#!/usr/bin/env bash
# Start the dynreg set in the background from a configuration.
#
#   scripts/start.sh [--config FILE] [--instance NAME] [--run DIR] [--record FILE | --no-record]
#                    [--output null|variable|slave] [-- ACQUISITION ARGS...]
#
# Builds the release binaries if needed, starts `dynreg up` (which starts and supervises every
# stage), waits until the pipeline stages report, and prints the run folder: logs/, pids/,
# events.log, recording.mcap. Stop with scripts/stop.sh.
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/lib.sh

config=config/dynreg.toml
instance=${DYNREG_INSTANCE:-dynreg}
run=""
up_args=()
while [ $# -gt 0 ]; do
  case "$1" in
    --config) config=$2; shift 2 ;;
    --instance) instance=$2; shift 2 ;;
    --run) run=$2; shift 2 ;;
    --record) up_args+=(--record "$2"); shift 2 ;;
    --no-record) up_args+=(--no-record); shift ;;
    --output) up_args+=(--output "$2"); shift 2 ;;
    --sim-rc8) up_args+=(--sim-rc8 "$2"); shift 2 ;;
    --) shift; break ;;
    -h|--help) sed -n '2,10p' "$0"; exit 0 ;;
    *) echo "start.sh: unknown option $1" >&2; exit 2 ;;
  esac
done

# DYNREG_PROFILE=debug uses the dev build (faster to build, what the tests use).
build_bins

# Without --run: a new folder under runs/, and runs/current points at it (what stop.sh and
# swap-acquisition.sh use by default). An explicit --run leaves runs/current alone.
if [ -z "$run" ]; then
  mkdir -p runs
  run="runs/$(run_stamp)-$instance"
  mkdir -p "$run"
  ln -sfn "$(cd "$run" && pwd)" runs/current
fi
mkdir -p "$run"
run=$(cd "$run" && pwd)

sup_pid=$(plan_file "$bin/dynreg" supervisor_pid --config "$config" --instance "$instance" --run "$run")
if [ -f "$sup_pid" ] && kill -0 "$(cat "$sup_pid")" 2>/dev/null; then
  echo "start.sh: a set is already running in $run" >&2
  exit 1
fi

export DYNREG_INSTANCE=$instance
sup_log=$(plan_file "$bin/dynreg" supervisor_log --config "$config" --instance "$instance" --run "$run")
nohup "$bin/dynreg" up --config "$config" --instance "$instance" --run "$run" \
  "${up_args[@]}" -- "$@" >"$sup_log" 2>&1 &
sup=$!

# Wait until every planned stage with a heartbeat reports (or the supervisor dies); the list
# is the stage plan's (`dynreg up --dry-run`), the one `dynreg up` starts from.
stages=$("$bin/dynreg" up --dry-run --config "$config" --instance "$instance" "${up_args[@]}" --heartbeats)
for _ in $(seq 1 100); do
  if ! kill -0 "$sup" 2>/dev/null; then
    echo "start.sh: dynreg up exited; see $sup_log:" >&2
    tail -n 20 "$sup_log" >&2
    exit 1
  fi
  if "$bin/dynreg" status --instance "$instance" --wait-for "$stages" \
       --timeout-s 0 >/dev/null 2>&1; then
    break
  fi
  sleep 0.2
done
"$bin/dynreg" status --instance "$instance" || true
echo "run folder: $run"
