#!/usr/bin/env bash
# The fault suite: start the simulated set (MicroScribe emulator on a pty, dynreg up in
# variable mode against dynreg-sim-rc8), arm it on the sinusoid profile, inject every fault
# on a seeded schedule for about N seconds (whole rounds, at least one), and print one table
# computed from the recordings, the controller's motion log and the injections
# (docs/faults.md). Exits non-zero when an invariant breaks.
#
#   scripts/faults.sh [--seconds N (default 60)] [--out DIR (default runs/faults-<time>)] [--seed N]
#
# DYNREG_PROFILE=debug uses the dev build (what CI built); DYNREG_NO_BUILD=1 uses the
# binaries as they are. DYNREG_BIN_DIR runs the binaries of that folder (copy them there
# first so that a rebuild does not swap them under a long run).
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/lib.sh

seconds=60
out=""
seed=1
while [ $# -gt 0 ]; do
  case "$1" in
    --seconds) seconds=$2; shift 2 ;;
    --out) out=$2; shift 2 ;;
    --seed) seed=$2; shift 2 ;;
    -h|--help) sed -n '2,13p' "$0"; exit 0 ;;
    *) echo "faults.sh: unknown option $1" >&2; exit 2 ;;
  esac
done
[ -n "$out" ] || out="runs/faults-$(run_stamp)"

build_bins
bin=${DYNREG_BIN_DIR:-$bin}
exec "$bin/dynreg-faults" --seconds "$seconds" --out "$out" --seed "$seed" --bin-dir "$bin" \
  --config config/dynreg.toml
