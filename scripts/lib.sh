# Shell functions the scripts share (sourced, not run).

# build_bins: builds every binary of the workspace for DYNREG_PROFILE (default release;
# debug is the dev build, faster to build, what the tests use) unless DYNREG_NO_BUILD is set
# (the binaries as they are), and sets bin to their folder (CARGO_TARGET_DIR is honoured).
build_bins() {
  local profile=${DYNREG_PROFILE:-release}
  if [ -z "${DYNREG_NO_BUILD:-}" ]; then
    if [ "$profile" = release ]; then cargo build --release --quiet --workspace --bins
    else cargo build --quiet --workspace --bins; fi
  fi
  bin=${CARGO_TARGET_DIR:-target}/$profile
}

# run_stamp: the UTC time now as YYYYMMDD-HHMMSS, what run folders are named with
# (runs/<what>-<stamp>; dynreg up's own: runs/<stamp>-<instance>).
run_stamp() {
  date -u +%Y%m%d-%H%M%S
}

# plan_binaries DYNREG UP-ARGS...: the binaries of the set `DYNREG up UP-ARGS` would run
# (dynreg and the process plan's, one a line), from `dynreg up --dry-run --json`.
plan_binaries() {
  local dynreg=$1; shift
  "$dynreg" up --dry-run --json "$@" |
    python3 -c 'import json, sys; print("dynreg"); [print(s["binary"]) for s in json.load(sys.stdin)["start"]]'
}

# plan_file DYNREG NAME UP-ARGS...: the path of the run folder's file NAME (supervisor_pid,
# pids, events, recording, ...: the keys of run_dir in `dynreg up --dry-run --json`) for the
# run folder UP-ARGS name with --run.
plan_file() {
  local dynreg=$1 name=$2; shift 2
  "$dynreg" up --dry-run --json "$@" |
    python3 -c 'import json, sys; print(json.load(sys.stdin)["run_dir"][sys.argv[1]])' "$name"
}

# register_and_arm BIN: captures a registration (retrying for about 10 s while the set comes
# up and until the jaw is still: `dynreg register` is refused until then) and arms exactly that one,
# by the id `dynreg register` prints. Prints both replies; fails naming the last reply.
register_and_arm() {
  local bin=$1 reply="" registration=""
  # Every 20 ms: a moving profile (the soak's sinusoid) is still long enough for a capture
  # only near its turning points (`[registration.capture] still_ms`), which a slower retry
  # can miss every time.
  for _ in $(seq 1 500); do
    if reply=$("$bin/dynreg" register); then
      echo "$reply"
      registration=$(printf '%s\n' "$reply" | sed -n 's/^arm it with: dynreg arm --registration \([0-9a-f]\{16\}\)$/\1/p')
      break
    fi
    sleep 0.02
  done
  [ -n "$registration" ] || { echo "$(basename "$0"): registration was refused: $reply" >&2; return 1; }
  # A passing refusal (the newest target older than the hold bound, as when a busy host
  # delayed a sample) is asked again for up to 5 s; any other refusal fails at once.
  for _ in $(seq 1 25); do
    if reply=$("$bin/dynreg" arm --registration "$registration"); then
      echo "$reply"
      return 0
    fi
    case $reply in
      *"refused (no-fresh-target)"*) sleep 0.2 ;;
      *) break ;;
    esac
  done
  echo "$reply"
  echo "$(basename "$0"): arming was refused: $reply" >&2
  return 1
}

# refuse_used_run_folder SCRIPT DIR: exits 2 when DIR already holds a run's recording. A
# second run there would record into recording-001.mcap beside the first, and the report,
# which reads the folder's segments as one recording, would mix the two runs.
refuse_used_run_folder() {
  local script=$1 dir=$2 found
  found=$(ls "$dir" 2>/dev/null | grep -E '^recording(-[0-9]+)?\.mcap$' | head -1 || true)
  if [ -n "$found" ]; then
    echo "$script: $dir already holds a run ($found): give a new --out folder (or remove that one)" >&2
    exit 2
  fi
}

