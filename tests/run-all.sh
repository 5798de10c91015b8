#!/usr/bin/env bash
# The README's test command: installs what the tests need, builds every
# binary (the integration tests start the real processes), then runs every
# test of the workspace. Arguments go to `cargo test` (e.g. a test name).
#
#   tests/run-all.sh            everything (what CI runs)
#   tests/run-all.sh --quick    the developer's loop: unit, property, offline
#                               and real-data tests, no process group, no
#                               outside clients (a few minutes once built)
set -euo pipefail
cd "$(dirname "$0")/.."

if [ "${1:-}" = "--quick" ]; then
  shift
  # Every crate's own tests; the tests/ crate (real processes, ptys,
  # outside clients) and the benches are left to the full run.
  exec cargo test --release --workspace --locked --exclude tilt3d-tests --exclude tilt3d-bench "$@"
fi

# Outside clients the tests run against, and tools they use:
#   mrpt-apps  MRPT's LMS2xx driver (rawlog-grabber) reads the virtual LMS291
#   systemd    systemd-analyze verifies the units in deploy/
#   nodejs npm Foxglove's WebSocket client watches the live view (tests/viz/)
need_debs=()
command -v rawlog-grabber >/dev/null 2>&1 || need_debs+=(mrpt-apps)
command -v systemd-analyze >/dev/null 2>&1 || need_debs+=(systemd)
command -v npm >/dev/null 2>&1 || need_debs+=(nodejs npm)
if [ ${#need_debs[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    echo "== installing Debian packages: ${need_debs[*]}"
    (apt-get update -qq && apt-get install -y -qq --no-install-recommends "${need_debs[@]}" >/dev/null) \
      || echo "warning: could not install ${need_debs[*]}; the tests that use them will fail" >&2
  else
    echo "warning: missing Debian packages: ${need_debs[*]} (install them as root:" \
      "apt-get install --no-install-recommends ${need_debs[*]}); the tests that use them will fail" >&2
  fi
fi

# Python's MCAP readers check the recording (tests/tests/viz.rs).
if ! python3 -c "import mcap, mcap_protobuf, foxglove_schemas_protobuf" >/dev/null 2>&1; then
  python3 -m pip install --quiet --disable-pip-version-check --root-user-action=ignore \
    mcap==1.6.0 mcap-protobuf-support==0.6.0 foxglove-schemas-protobuf==0.4.0 \
    || echo "warning: could not install the Python MCAP packages; the viz test will fail" >&2
fi
# Eclipse Zenoh's Python binding reads the bridge's keys (tests/tests/bridge.rs).
if ! python3 -c "import zenoh" >/dev/null 2>&1; then
  python3 -m pip install --quiet --disable-pip-version-check --root-user-action=ignore eclipse-zenoh==1.10.2 \
    || echo "warning: could not install eclipse-zenoh; the bridge test will fail" >&2
fi
# ROS 2 tools without ROS read the bridge's ROS 2 node (tests/tests/ros2.rs).
if ! python3 -c "import rosbags, pamoja.ros2, zenoh_ros2_sdk" >/dev/null 2>&1; then
  python3 -m pip install --quiet --disable-pip-version-check --root-user-action=ignore \
    rosbags==0.11.9 pamoja-ros2==0.2.0 zenoh-ros2-sdk==0.1.8 eclipse-zenoh==1.10.2 \
    || echo "warning: could not install rosbags, pamoja-ros2 and zenoh-ros2-sdk; the ROS 2 test will fail" >&2
fi
if [ ! -d tests/viz/node_modules ]; then
  npm ci --prefix tests/viz --no-audit --no-fund --loglevel=error >/dev/null \
    || echo "warning: npm ci in tests/viz failed (Node.js and npm needed); the viz test will fail" >&2
fi
cargo build --release --workspace --bins --locked
cargo test --release --workspace --locked "$@"
