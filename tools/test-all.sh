#!/usr/bin/env bash
# The whole test suite, on a fresh machine: installs what the tests need (the Cortex-M target, QEMU, the
# Python reference tools), then runs every test of the workspace with the optimized test profile.
#
#   tools/test-all.sh            # what CI runs (after fmt and clippy)
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."

rustup target list --installed | grep -qx thumbv7em-none-eabihf || rustup target add thumbv7em-none-eabihf
if ! command -v qemu-system-arm >/dev/null; then
    echo "test-all: installing qemu-system-arm" >&2
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq && apt-get install -y -qq qemu-system-arm >/dev/null
fi
bash tools/setup-venv.sh

# The MCU build of the core: no std, no alloc.
cargo build -q -p tandem-core --target thumbv7em-none-eabihf
cargo test --workspace
