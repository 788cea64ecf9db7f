#!/usr/bin/env bash
# The whole test suite, on a fresh machine: installs what the tests need (the Cortex-M and aarch64 Linux
# targets, QEMU system and user emulation, the aarch64 cross linker, the Python reference tools:
# CasADi/IPOPT, Pinocchio; MuJoCo 3.17), fuzzes the wire decoders briefly (tools/fuzz.sh), then runs every
# test of the workspace with the optimized test profile, and the MuJoCo plant's tests (feature `mujoco`).
#
#   tools/test-all.sh            # what CI runs (after fmt and clippy)
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."

# The Cortex-M target and QEMU for the firmware; the aarch64 Linux target, its cross linker and qemu-user
# for the Go2's onboard computer class (host-sim/tests/aarch64_qemu.rs).
for target in thumbv7em-none-eabihf aarch64-unknown-linux-gnu; do
    rustup target list --installed | grep -qx "$target" || rustup target add "$target"
done
packages=()
command -v qemu-system-arm >/dev/null || packages+=(qemu-system-arm)
command -v qemu-aarch64 >/dev/null || packages+=(qemu-user)
command -v aarch64-linux-gnu-gcc >/dev/null || packages+=(gcc-aarch64-linux-gnu)
if [ ${#packages[@]} -gt 0 ]; then
    echo "test-all: installing ${packages[*]}" >&2
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq && apt-get install -y -qq "${packages[@]}" >/dev/null
fi
bash tools/setup-venv.sh
# The Pinocchio cross-check must run here, not skip.
export CI_REQUIRE_PIN=1

# The MCU build of the core: no std, no alloc.
cargo build -q -p tandem-core --target thumbv7em-none-eabihf

# Coverage-guided fuzzing of the wire decoders, 8 s a target on the committed corpus (about 2 min with the
# build); `cargo test --workspace` below replays the corpus through the same checks.
bash tools/fuzz.sh 8

# The full-order plant links libmujoco from the venv (MUJOCO_DYNAMIC_LINK_DIR, LD_LIBRARY_PATH). The
# runtime's end-to-end tests (host-linux/tests/bridge_e2e.rs) drive `tandem-sim bridge`, built with the
# feature, in release (the test profile's binary would be rebuilt without it by the workspace's tests).
eval "$(bash tools/setup-mujoco.sh)"
cargo build -q --release -p tandem-sim --features mujoco
export TANDEM_SIM_BRIDGE="$PWD/target/release/tandem-sim"
# The simulator and the Go2 runtime for aarch64 Linux; the simulator runs under qemu-aarch64 in the tests.
cargo build -q --release -p tandem-sim -p tandem-linux --target aarch64-unknown-linux-gnu
export TANDEM_SIM_AARCH64="$PWD/target/aarch64-unknown-linux-gnu/release/tandem-sim"
cargo test --workspace
# The flop counter of the benchmarks (feature `flops`), alone: its count is global.
cargo test -q -p tandem-core --features flops --lib flops

cargo test -p tandem-sim --features mujoco --test mujoco_scene --test mujoco_loop --test estimator_mujoco --test bridge
