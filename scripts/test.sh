#!/usr/bin/env bash
# The test command: builds every binary (the system tests start the real processes), runs
# every test of the workspace, then the system tests one binary at a time.
#
# The system tests run once each: a test that needs a retry is a bug in the test or in
# dynreg. Timing bounds are judged against a host witness (tests/src/lib.rs, HostWitness),
# so a stall of the shared machine is told apart from dynreg's own lateness.
set -euo pipefail
cd "$(dirname "$0")/.."
# Python's mcap package, for services/recording/tests/python_mcap.rs (cut-off segments in the
# standard reader); that test fails, naming this command, when it is missing.
[ -d target/pydeps/mcap-1.6.0.dist-info ] ||
  python3 -m pip install --quiet --disable-pip-version-check --target target/pydeps mcap==1.6.0
# The iceoryx2 Python package, for tests/python_example.rs (examples/python/follow.py).
[ -d target/pydeps/iceoryx2-0.10.0.dist-info ] ||
  python3 -m pip install --quiet --disable-pip-version-check --target target/pydeps iceoryx2==0.10.0
# pyigtl (with numpy and crcmod), an OpenIGTLink client that is not dynreg's, for
# tests/igtl.rs (tests/python/igtl_client.py).
[ -d target/pydeps/pyigtl-0.3.4.dist-info ] ||
  python3 -m pip install --quiet --disable-pip-version-check --target target/pydeps pyigtl==0.3.4
# jsonschema, a JSON-schema validator that is not dynreg's, for tests/schemas.rs (every
# message of a run against its channel's schema and Foxglove's).
[ -d target/pydeps/jsonschema-4.26.0.dist-info ] ||
  python3 -m pip install --quiet --disable-pip-version-check --target target/pydeps jsonschema==4.26.0
# Debian's chromium and its driver, and selenium 4.40.0 to drive them, for tests/operator.rs
# (the operator page in a real headless browser; tests/python/operator_page.py). CI runs this
# as root on a fresh machine.
if [ ! -x /usr/bin/chromium ] || [ ! -x /usr/bin/chromedriver ]; then
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium chromium-driver
fi
[ -d target/pydeps/selenium-4.40.0.dist-info ] ||
  python3 -m pip install --quiet --disable-pip-version-check --target target/pydeps selenium==4.40.0
cargo build --workspace --bins
cargo test --workspace --exclude dynreg-system-tests "$@"
# Every [[test]] of tests/Cargo.toml, so a new system test is never left out.
system_tests=$(sed -n 's/^name = "\(.*\)"$/\1/p' tests/Cargo.toml | grep -v '^dynreg-system-tests$')
[ -n "$system_tests" ] || { echo "test.sh: no system tests found in tests/Cargo.toml" >&2; exit 1; }
for t in $system_tests; do
  cargo test -p dynreg-system-tests --test "$t" "$@"
done
