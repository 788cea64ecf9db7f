#!/usr/bin/env bash
# Create (idempotently) the Python virtual environment used by the IPOPT
# reference tools at <repo>/.venv and install tools/requirements.txt into it.
#
#   bash tools/setup-venv.sh          # quiet when everything is already installed
#   .venv/bin/python tools/ipopt_reference.py INSTANCE.json
#
# Needs only python3 (>= 3.9, tested with 3.11) and network access to PyPI.
# The requirements are re-installed only when tools/requirements.txt changes
# (a stamp file inside the venv records the installed requirement set).
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
repo="$(cd "$here/.." && pwd)"
venv="${VENV:-$repo/.venv}"
req="$here/requirements.txt"
stamp="$venv/.tandem-requirements.sha256"
python="${PYTHON:-python3}"

if [ ! -x "$venv/bin/python" ]; then
    echo "setup-venv: creating $venv" >&2
    "$python" -m venv "$venv"
fi

want="$(sha256sum "$req" | cut -d' ' -f1)"
have="$(cat "$stamp" 2>/dev/null || true)"
if [ "$want" != "$have" ] || ! "$venv/bin/python" -c 'import casadi, numpy, pinocchio, cyclonedds, mcap' 2>/dev/null; then
    echo "setup-venv: installing $req" >&2
    "$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$req"
    echo "$want" > "$stamp"
fi
