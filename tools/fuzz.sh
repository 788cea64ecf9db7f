#!/usr/bin/env bash
# Coverage-guided fuzzing of the core's wire decoders and of the text parsers (scenario, configuration,
# instance and result files; fuzz/, checks in fuzz/checks/). Builds the libFuzzer
# targets on the stable toolchain: plain cargo with the sanitizer-coverage codegen flags cargo-fuzz passes
# with `--sanitizer none` (stable options: no nightly, no cargo-fuzz to install; libfuzzer-sys compiles
# libFuzzer with the system's C++ compiler). Then runs each target for a bounded time on its committed
# corpus, fuzz/corpus/<target>/, and fails on the first crash (its input: fuzz/artifacts/<target>/).
#
#   tools/fuzz.sh [SECONDS]               # each target SECONDS (default 20); the corpus is left as it is
#   tools/fuzz.sh --minimize [SECONDS]    # the same, then the corpus merged with what the run found and
#                                         # minimized (libFuzzer -merge=1): review and commit fuzz/corpus/
#   FUZZ_TARGETS="link_can dds_rpc" tools/fuzz.sh 60    # some targets only
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."

minimize=0
if [ "${1:-}" = --minimize ]; then
    minimize=1
    shift
fi
seconds=${1:-20}
targets=${FUZZ_TARGETS:-link_envelope link_stream link_can link_messages dds_go2 dds_pose dds_rpc
    toml_scenario toml_config json_instance json_result}

command -v c++ >/dev/null || {
    echo "fuzz: installing g++ (libFuzzer is C++)" >&2
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq && apt-get install -y -qq g++ >/dev/null
}

# The host triple as an explicit --target keeps the instrumentation off build scripts and proc macros.
host=$(rustc -vV | sed -n 's/^host: //p')
flags=(
    -Cpasses=sancov-module
    -Cllvm-args=-sanitizer-coverage-level=4
    -Cllvm-args=-sanitizer-coverage-inline-8bit-counters
    -Cllvm-args=-sanitizer-coverage-pc-table
    -Cllvm-args=-sanitizer-coverage-trace-compares
    -Cllvm-args=-simplifycfg-branch-fold-threshold=0
    --cfg fuzzing
    # A wrapped integer or a failed debug assertion in a decoder is a finding too.
    -Cdebug-assertions
    -Coverflow-checks
)
case "$host" in *-linux-*) flags+=(-Cllvm-args=-sanitizer-coverage-stack-depth) ;; esac
RUSTFLAGS="${flags[*]}" cargo build -q --manifest-path fuzz/Cargo.toml --release --target "$host" --bins
bin="fuzz/target/$host/release"

# The receivers' buffers hold 8 KiB envelopes (8227 bytes COBS-framed): inputs may grow past them.
options=(-max_len=12288 -timeout=10 -rss_limit_mb=2048 -print_final_stats=1)
scratch=$(mktemp -d)
trap 'rm -rf "$scratch"' EXIT
for target in $targets; do
    corpus="fuzz/corpus/$target"
    found="$scratch/$target"
    mkdir -p "$corpus" "$found" "fuzz/artifacts/$target"
    echo "fuzz: $target, ${seconds}s on $(find "$corpus" -type f | wc -l) inputs" >&2
    # New inputs go to the scratch folder (the first one), so that a run leaves the corpus unchanged.
    log="$scratch/$target.log"
    if ! "$bin/$target" "${options[@]}" -max_total_time="$seconds" -artifact_prefix="fuzz/artifacts/$target/" \
        "$found" "$corpus" >"$log" 2>&1; then
        grep -m1 -A3 'panicked at' "$log" >&2 || true
        tail -n 12 "$log" >&2
        echo "fuzz: $target failed; the input is in fuzz/artifacts/$target/" >&2
        exit 1
    fi
    grep -E '^#[0-9]+[[:space:]]+(INITED|DONE)|^stat::(number_of_executed_units|average_exec_per_sec)' "$log" >&2
    if [ "$minimize" = 1 ]; then
        # The seeds stay (a valid message of every kind, the shipped files, for the replay test), and so do
        # the inputs that once failed a check (crash-*, regressions); of the rest, a smallest set of inputs
        # that reaches every edge still unreached (greedy set cover, a third fewer files than libFuzzer's
        # plain merge; hit counts ignored: they would keep hundreds more).
        merged="$scratch/$target.merged"
        mkdir -p "$merged"
        find "$corpus" \( -name 'seed-*' -o -name 'crash-*' \) -exec cp {} "$merged" \;
        "$bin/$target" "${options[@]}" -use_counters=0 -set_cover_merge=1 "$merged" "$corpus" "$found" 2>&1 |
            grep -E '^MERGE-OUTER: [0-9]+ new' >&2
        rm -rf "$corpus"
        mv "$merged" "$corpus"
        echo "fuzz: $target corpus: $(find "$corpus" -type f | wc -l) inputs, $(cat "$corpus"/* | wc -c) bytes" >&2
    fi
done
