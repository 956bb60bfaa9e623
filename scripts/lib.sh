# Shell functions the scripts share (sourced, not run).

# register_and_arm BIN: captures a registration (retrying for up to 10 s while the set comes
# up: `dynreg register` is refused until registration has samples) and arms exactly that one,
# by the id `dynreg register` prints. Prints the register reply; fails naming the last reply.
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
  "$bin/dynreg" arm --registration "$registration"
}
