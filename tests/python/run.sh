#!/usr/bin/env bash
# Runs the independent Python client tests against the real vehicle binary.
# Installs eclipse-zenoh, protobuf, grpcio-tools and pytest into a virtualenv;
# if that is impossible, prints SKIPPED with the reason and exits 0 so the
# rest of `make test` counts it as skipped, not passed.
set -uo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/../.." && pwd)"
venv="${TANDEM_PY_VENV:-${CARGO_TARGET_DIR:-$root/target}/pyenv}"
reqs="eclipse-zenoh==1.10.2 protobuf==5.29.5 grpcio-tools==1.71.0 pytest==8.3.5"
skip() { echo "SKIPPED python independent-client tests: $1"; exit 0; }
if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv" >/dev/null 2>&1 || skip "python3 -m venv failed (install python3-venv)"
fi
if ! "$venv/bin/python" -c "import zenoh, google.protobuf, grpc_tools, pytest" >/dev/null 2>&1; then
  "$venv/bin/pip" install --quiet $reqs >"$venv/pip.log" 2>&1 || skip "pip could not install $reqs (see $venv/pip.log)"
fi
cd "$root"
exec "$venv/bin/python" -m pytest -q "$here"
