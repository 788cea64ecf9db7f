#!/usr/bin/env bash
# Flash and RAM footprint of the tandem smoke firmware (thumbv7em-none-eabihf, QEMU mps2-an386), and its
# stack high-water mark when qemu-system-arm is available.
#
# Usage: tools/firmware-size.sh [--no-build] [--no-run]
#   Builds `cargo build --release -p tandem-firmware --target thumbv7em-none-eabihf` into
#   target/firmware (the directory the QEMU test uses), reads the ELF's section sizes with the first of
#   arm-none-eabi-size, llvm-size (Debian's or rustup's llvm-tools) or binutils' size, and prints
#     flash = .vector_table + .text + .rodata + .data   (what is programmed: code, constants, .data image)
#     ram   = .data + .bss + .uninit                    (statics; the stack comes on top)
#   then runs the firmware once under QEMU for the stack line it prints.
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
target=thumbv7em-none-eabihf
target_dir="${FIRMWARE_TARGET_DIR:-$root/target/firmware}"
elf="$target_dir/$target/release/tandem-firmware"
build=1
run=1
for arg in "$@"; do
    case "$arg" in
        --no-build) build=0 ;;
        --no-run) run=0 ;;
        -h | --help)
            sed -n '2,12p' "$0"
            exit 0
            ;;
        *)
            echo "unknown argument: $arg" >&2
            exit 2
            ;;
    esac
done

if [[ $build == 1 ]]; then
    # RUSTFLAGS would replace the target rustflags of .cargo/config.toml (and drop -Tlink.x).
    (cd "$root" && env -u RUSTFLAGS CARGO_TARGET_DIR="$target_dir" \
        cargo build --quiet --release -p tandem-firmware --target "$target")
fi
[[ -f $elf ]] || {
    echo "no firmware ELF at $elf (build it, or drop --no-build)" >&2
    exit 1
}

size_tool=""
sysroot_bin="$(rustc --print sysroot 2>/dev/null)/lib/rustlib/$(rustc -vV 2>/dev/null | sed -n 's/^host: //p')/bin"
for t in arm-none-eabi-size llvm-size "$sysroot_bin/llvm-size" $(compgen -c llvm-size- 2>/dev/null | sort -u) size; do
    if command -v "$t" >/dev/null 2>&1 && "$t" -A "$elf" >/dev/null 2>&1; then
        size_tool="$t"
        break
    fi
done
[[ -n $size_tool ]] || {
    echo "no size tool found: apt-get install -y binutils-arm-none-eabi (or llvm), or rustup component add llvm-tools" >&2
    exit 1
}

"$size_tool" -A "$elf" | awk -v tool="$size_tool" -v elf="$elf" '
    { s[$1] = $2 }
    END {
        flash = s[".vector_table"] + s[".text"] + s[".rodata"] + s[".data"]
        ram = s[".data"] + s[".bss"] + s[".uninit"]
        printf "firmware: %s\n", elf
        printf "size tool: %s\n", tool
        printf "  .vector_table %8d\n  .text         %8d\n  .rodata       %8d\n", s[".vector_table"], s[".text"], s[".rodata"]
        printf "  .data         %8d\n  .bss          %8d\n  .uninit       %8d\n", s[".data"], s[".bss"], s[".uninit"]
        printf "flash (text+rodata+data): %d bytes (%.1f KiB)\n", flash, flash / 1024
        printf "ram (data+bss+uninit):    %d bytes (%.1f KiB), plus the stack\n", ram, ram / 1024
    }'

if [[ $run == 1 ]]; then
    if command -v qemu-system-arm >/dev/null 2>&1; then
        out="$(timeout 120 qemu-system-arm -cpu cortex-m4 -machine mps2-an386 -nographic \
            -semihosting-config enable=on,target=native -kernel "$elf" </dev/null)" || {
            echo "firmware run under qemu failed (status $?)" >&2
            exit 1
        }
        line="$(grep '^# stack_high_water_bytes' <<<"$out" || true)"
        echo "stack high-water: ${line#\# stack_high_water_bytes: } bytes (painted-stack measurement under QEMU)"
    else
        echo "stack high-water: not measured (qemu-system-arm missing; apt-get install -y qemu-system-arm)"
    fi
fi
