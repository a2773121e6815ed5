#!/usr/bin/env bash
# Runs the independent Python client tests against the real vehicle binary.
# Installs eclipse-zenoh, protobuf, grpcio-tools and pytest into a virtualenv;
# if that is impossible, prints SKIPPED with the reason and exits 0 so the
# rest of `make test` runs. Then tries lanelet2 on its own (the Lanelet2
# cross-check skips itself without it), and cantools, python-can and msgpack
# likewise for the CAN cross-checks.
# With $TANDEM_SKIP_FILE set, every skip (the whole suite here, single tests
# by conftest.py) is appended to that file as a `SKIPPED ...` line, which
# `make test` prints as its last lines so a skip is never taken for a pass.
set -uo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/../.." && pwd)"
venv="${TANDEM_PY_VENV:-${CARGO_TARGET_DIR:-$root/target}/pyenv}"
reqs="eclipse-zenoh==1.10.2 protobuf==5.29.5 grpcio-tools==1.71.0 pytest==8.3.5"
skip() {
  echo "SKIPPED python independent-client tests: $1"
  if [ -n "${TANDEM_SKIP_FILE:-}" ]; then
    echo "SKIPPED python independent-client tests (all of tests/python): $1" >>"$TANDEM_SKIP_FILE"
  fi
  exit 0
}
if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv" >/dev/null 2>&1 || skip "python3 -m venv failed (install python3-venv)"
fi
if ! "$venv/bin/python" -c "import zenoh, google.protobuf, grpc_tools, pytest" >/dev/null 2>&1; then
  "$venv/bin/pip" install --quiet $reqs >"$venv/pip.log" 2>&1 || skip "pip could not install $reqs (see $venv/pip.log)"
fi
# Optional: the official lanelet2 package for test_lanelet2_crosscheck.py. A
# failed install only skips that test (it says why), never the others.
l2req="lanelet2==1.2.3"
if ! "$venv/bin/python" -c "import importlib.metadata as m, lanelet2; assert m.version('lanelet2') == '${l2req#*==}'" >/dev/null 2>&1; then
  "$venv/bin/pip" install --quiet "$l2req" >"$venv/pip-lanelet2.log" 2>&1 \
    || echo "NOTE: pip could not install $l2req (see $venv/pip-lanelet2.log); the lanelet2 cross-check will be skipped"
fi
# Optional: cantools for test_can_crosscheck.py (our DBC codec against an
# independent one), and python-can + msgpack for test_python_can_peer.py (an
# independent peer on our UDP CAN bus). A failed install only skips those.
canreqs="cantools==45.1.0 python-can==4.6.1 msgpack==1.1.0"
if ! "$venv/bin/python" -c "
import importlib.metadata as m
assert m.version('cantools') == '45.1.0' and m.version('python-can') == '4.6.1' and m.version('msgpack') == '1.1.0'
" >/dev/null 2>&1; then
  "$venv/bin/pip" install --quiet $canreqs >"$venv/pip-can.log" 2>&1 \
    || echo "NOTE: pip could not install $canreqs (see $venv/pip-can.log); the CAN cross-checks will be skipped"
fi
cd "$root"
# -rP: show what passing tests print (the cross-checks' counts and worst differences).
exec "$venv/bin/python" -m pytest -q -rP "$here"
