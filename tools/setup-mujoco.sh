#!/usr/bin/env bash
# Install (idempotently) MuJoCo for tandem's full-order simulator (`tandem-sim` feature `mujoco`).
#
#   bash tools/setup-mujoco.sh          # install, then print the two `export` lines
#   source tools/setup-mujoco.sh        # install and export them into the current shell
#   eval "$(bash tools/setup-mujoco.sh)"  # the same, from a script that must not be sourced into
#
#   cargo test -p tandem-sim --features mujoco --release
#
# What it does:
#   1. creates the repo's Python venv (<repo>/.venv, via tools/setup-venv.sh) if it is absent;
#   2. installs the PyPI wheel mujoco==3.17.0 into it (skipped when that version is already there);
#   3. makes <repo>/.venv/mujoco-lib/libmujoco.so a symlink to the wheel's libmujoco.so.3.17.0 —
#      the directory the Rust crate `mujoco-rs` links against through MUJOCO_DYNAMIC_LINK_DIR at build
#      time, and that must be on LD_LIBRARY_PATH at run time;
#   4. prints (or, when sourced, exports) MUJOCO_DYNAMIC_LINK_DIR and LD_LIBRARY_PATH.
#
# Needs python3 (>= 3.9) and access to PyPI; nothing else (no MuJoCo tarball, no system package).
# VENV and PYTHON are honoured as in tools/setup-venv.sh.

# Sourced: run this same file as a separate process (so that `set -e` and its failures stay out of the
# caller's shell) and evaluate the `export` lines it prints.
if [ "${BASH_SOURCE[0]}" != "$0" ]; then
    if _tandem_mj_exports="$(bash "${BASH_SOURCE[0]}")"; then
        eval "$_tandem_mj_exports"
        echo "setup-mujoco: exported MUJOCO_DYNAMIC_LINK_DIR=$MUJOCO_DYNAMIC_LINK_DIR (also on LD_LIBRARY_PATH)" >&2
        unset _tandem_mj_exports
    else
        unset _tandem_mj_exports
        echo "setup-mujoco: failed" >&2
        return 1
    fi
    return 0
fi

set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
repo="$(cd "$here/.." && pwd)"
venv="${VENV:-$repo/.venv}"
version="3.17.0"
lib="$venv/mujoco-lib"

if [ ! -x "$venv/bin/python" ]; then
    echo "setup-mujoco: no venv at $venv, creating it with tools/setup-venv.sh" >&2
    VENV="$venv" bash "$here/setup-venv.sh" >&2
fi

have="$("$venv/bin/python" -c 'import mujoco; print(mujoco.__version__)' 2>/dev/null || true)"
if [ "$have" != "$version" ]; then
    echo "setup-mujoco: installing mujoco==$version into $venv (had: ${have:-none})" >&2
    "$venv/bin/python" -m pip install --quiet --disable-pip-version-check "mujoco==$version" >&2
fi

pkg="$("$venv/bin/python" -c 'import mujoco, os; print(os.path.dirname(mujoco.__file__))')"
so="$pkg/libmujoco.so.$version"
if [ ! -f "$so" ]; then
    echo "setup-mujoco: $so not found in the installed wheel" >&2
    exit 1
fi
mkdir -p "$lib"
# libmujoco.so for the linker; libmujoco.so.<version>, the library's soname, for the run-time loader.
for name in libmujoco.so "libmujoco.so.$version"; do
    if [ "$(readlink "$lib/$name" 2>/dev/null || true)" != "$so" ]; then
        ln -sfn "$so" "$lib/$name"
    fi
done

# Only these two lines go to stdout.
echo "export MUJOCO_DYNAMIC_LINK_DIR='$lib'"
echo "export LD_LIBRARY_PATH='$lib'\${LD_LIBRARY_PATH:+:\$LD_LIBRARY_PATH}"
