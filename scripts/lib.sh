# Shell functions the scripts share (sourced, not run).

# register_and_arm BIN: captures a registration (retrying for up to 10 s while the set comes
# up: `dynreg register` is refused until registration has samples) and arms exactly that one,
# by the id `dynreg register` prints. Prints both replies; fails naming the last reply.
register_and_arm() {
  local bin=$1 reply="" registration=""
  for _ in $(seq 1 50); do
    if reply=$("$bin/dynreg" register); then
      echo "$reply"
      registration=$(printf '%s\n' "$reply" | sed -n 's/^arm it with: dynreg arm --registration \([0-9a-f]\{16\}\)$/\1/p')
      break
    fi
    sleep 0.2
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
