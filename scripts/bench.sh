#!/usr/bin/env bash
# The benchmark of issue 11, in one run: the pipeline (dynreg up --output null) against a UDP
# chain of the same shape (4 processes, 3 hops, the same payload sizes and rate), interleaved
# in rounds; then system calls per sample per stage (strace), a rate sweep (500 Hz .. 4 kHz),
# restart-to-first-sample per stage, and a tracking round (variable mode against
# dynreg-sim-rc8: the drill tip against the truth). Prints the table; writes OUT/bench.json,
# OUT/bench.png, OUT/bench.txt and each round's folder (OUT/rounds/).
#
#   scripts/bench.sh [--bin-dir DIR] [--config FILE] [--out DIR] [--label TEXT]
#                    [--load N] [--realtime on|off] [-- dynreg-bench OPTIONS]
#
# --load N: N CPU-bound processes and a writer that fsyncs 1 MiB at a time run beside both
# chains for the whole benchmark (started and stopped by this script), as a busy cell PC.
# --realtime on|off: both chains real-time (the pipeline's stages and the UDP chain's
# stand-ins at the same SCHED_FIFO priorities) or both normally scheduled; default: as
# `[realtime]` says (on). The label says which.
#
# --bin-dir: the dynreg binaries to measure (e.g. another checkout's target/release);
# default: this checkout's release build (built first). They are copied into OUT/bin first,
# so a rebuild elsewhere cannot swap them mid-run (removed at the end).
# --config: the configuration those binaries read; default: DIR/../../config/dynreg.toml when
# DIR is a checkout's target/release, else this checkout's config/dynreg.toml.
# dynreg-bench options: --rounds N (3), --round-seconds S (10), --strace-seconds S (3),
# --sweep-periods-us 2000,1000,500,250, --sweep-seconds S (5), --no-restarts, --profile NAME,
# --tracking-seconds S (10: variable mode against dynreg-sim-rc8 on output.address, the drill
# tip against the truth; 0: none), --tracking-profile NAME (sinusoid);
# target/release/dynreg-bench --help lists them all.
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/lib.sh

bin_dir=""
config=""
out=""
label=""
load=0
realtime=""
while [ $# -gt 0 ]; do
  case "$1" in
    --bin-dir) bin_dir=$2; shift 2 ;;
    --config) config=$2; shift 2 ;;
    --out) out=$2; shift 2 ;;
    --label) label=$2; shift 2 ;;
    --load) load=$2; shift 2 ;;
    --realtime) realtime=$2; shift 2 ;;
    --) shift; break ;;
    -h|--help) sed -n '2,26p' "$0"; exit 0 ;;
    *) echo "bench.sh: unknown option $1 (dynreg-bench options go after --)" >&2; exit 2 ;;
  esac
done

echo "== building" >&2
DYNREG_PROFILE=release build_bins
if [ -z "$bin_dir" ]; then
  bin_dir=$bin
  if [ -z "$label" ]; then
    label=$(git rev-parse --short HEAD 2>/dev/null || echo unknown)
    if ! git diff --quiet HEAD -- services messages 2>/dev/null; then label="$label+dirty"; fi
  fi
fi
[ -n "$label" ] || label=$bin_dir
if [ -z "$config" ]; then
  config=config/dynreg.toml
  if [ -f "$bin_dir/../../config/dynreg.toml" ]; then config="$bin_dir/../../config/dynreg.toml"; fi
fi
[ -n "$out" ] || out="runs/bench-$(run_stamp)"
mkdir -p "$out/bin"
[ -x "$bin_dir/dynreg" ] || { echo "bench.sh: $bin_dir/dynreg not found (build it first)" >&2; exit 1; }
# The set's binaries, as the measured binaries' own process plan names them (binaries from
# before the OpenIGTLink server plan none): the null sink's for the latency rounds, and
# variable mode's (the simulated controller too) for the tracking round.
for b in $( (plan_binaries "$bin_dir/dynreg" --config "$config" --output null
             plan_binaries "$bin_dir/dynreg" --config "$config" --output variable) | sort -u); do
  [ -x "$bin_dir/$b" ] || { echo "bench.sh: $bin_dir/$b not found (build it first)" >&2; exit 1; }
  cp "$bin_dir/$b" "$out/bin/"
done
cp "$bin/dynreg-bench" "$bin/dynreg-bench-udp" "$out/bin/"
case "$load" in ''|*[!0-9]*) echo "bench.sh: --load N: expected a number of processes" >&2; exit 2 ;; esac
case "$realtime" in
  '') ;;
  on) export DYNREG_REALTIME=1; label="$label, real-time on" ;;
  off) export DYNREG_REALTIME=0; label="$label, real-time off" ;;
  *) echo "bench.sh: --realtime on|off, not $realtime" >&2; exit 2 ;;
esac
load_pids=()
stop_load() {
  for p in "${load_pids[@]}"; do kill "$p" 2>/dev/null || true; done
  for p in "${load_pids[@]}"; do wait "$p" 2>/dev/null || true; done
  rm -f "$out/load.fsync"
}
trap 'stop_load; rm -rf "$out/bin"' EXIT
if [ "$load" -gt 0 ]; then
  for _ in $(seq 1 "$load"); do
    sh -c 'while :; do :; done' &
    load_pids+=($!)
  done
  sh -c "while :; do dd if=/dev/zero of='$out/load.fsync' bs=64k count=16 conv=fsync status=none; done" &
  load_pids+=($!)
  label="$label, load $load CPU + fsync"
  echo "== load: $load CPU-bound processes and an fsync writer (pids ${load_pids[*]})" >&2
fi

"$out/bin/dynreg-bench" --bin-dir "$out/bin" --udp-bin "$out/bin/dynreg-bench-udp" \
  --config "$config" --out "$out" --label "$label" "$@"
echo "report: $out/bench.json, $out/bench.png" >&2
