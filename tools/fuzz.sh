#!/usr/bin/env bash
# Coverage-guided fuzzing of the loaders with libFuzzer (libfuzzer-sys), without cargo-fuzz:
# the flags cargo-fuzz passes for coverage are stable rustc options (LLVM's sanitizer-coverage
# pass), so stable Rust builds the targets as they are. AddressSanitizer, the one -Z flag
# cargo-fuzz adds, is left out: the code fuzzed is safe Rust, where a panic is the failure.
#
#   bash tools/fuzz.sh build                   # build the four targets (and the seed maker)
#   bash tools/fuzz.sh seeds                   # rewrite tools/fuzz/seeds/ (committed)
#   bash tools/fuzz.sh run TARGET RUNS [ARGS]  # RUNS executions of TARGET (or all), from the seeds
#   bash tools/fuzz.sh ci                      # a few seconds per target: CI's bounded run
#
# Targets: scene_toml, gltf_import, image_decode, exr_compare (tools/fuzz/fuzz_targets/).
# Each run's corpus grows in $FUZZ_DIR/corpus/TARGET (outside the repository); a crash is
# saved as $FUZZ_DIR/artifacts/TARGET/crash-* and the script exits non-zero. A crashing input
# goes into tests/fuzz_regressions/TARGET/, which the test suite replays.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${FUZZ_TARGET_DIR:-$HOME/.cache/dofray-fuzz-target}"
FUZZ_DIR="${FUZZ_DIR:-$HOME/.cache/dofray-fuzz}"
TRIPLE="$(rustc -vV | sed -n 's/^host: //p')"
TARGETS="scene_toml gltf_import image_decode exr_compare"
# What cargo-fuzz passes (less -Zsanitizer=address): edge coverage with 8-bit counters, the PC
# table for coverage reports, comparison tracing for the value profile; --cfg fuzzing as it does.
COVERAGE="-Cpasses=sancov-module -Cllvm-args=-sanitizer-coverage-level=4 -Cllvm-args=-sanitizer-coverage-inline-8bit-counters -Cllvm-args=-sanitizer-coverage-pc-table -Cllvm-args=-sanitizer-coverage-trace-compares --cfg fuzzing -Cdebug-assertions -Coverflow-checks"
manifest=tools/fuzz/Cargo.toml
bin_dir="$CARGO_TARGET_DIR/$TRIPLE/release"

build() {
    # --target: the flags reach the fuzzed code only, not build scripts (the engine's embeds
    # the shaders with glslang at build time).
    # The targets only: the seed maker has no libFuzzer to resolve the coverage hooks.
    local bins=()
    for t in $TARGETS; do bins+=(--bin "$t"); done
    RUSTFLAGS="$COVERAGE" cargo build --release --target "$TRIPLE" --manifest-path "$manifest" "${bins[@]}"
}

# A single target's run: libFuzzer's own flags after the runs; the seeds and the corpus so far.
run_one() {
    local t=$1 runs=$2; shift 2
    local corpus="$FUZZ_DIR/corpus/$t" artifacts="$FUZZ_DIR/artifacts/$t/"
    mkdir -p "$corpus" "$artifacts"
    "$bin_dir/$t" -runs="$runs" -artifact_prefix="$artifacts" -max_len="${MAX_LEN:-262144}" \
        -rss_limit_mb=4096 -timeout=20 -print_final_stats=1 "$@" "$corpus" "tools/fuzz/seeds/$t"
}

case "${1:-}" in
    build) build ;;
    seeds)
        cargo run --release --target "$TRIPLE" --manifest-path "$manifest" --no-default-features --bin make_seeds ;;
    run)
        build
        t=${2:?target or all}; runs=${3:?number of executions}; shift 3
        if [ "$t" = all ]; then for x in $TARGETS; do run_one "$x" "$runs" "$@"; done; else run_one "$t" "$runs" "$@"; fi ;;
    ci)
        build
        # Bounded by time, a few seconds each (-runs=-1: no bound on the count), from the
        # committed seeds alone (no corpus kept).
        for t in $TARGETS; do
            FUZZ_DIR="$(mktemp -d)" run_one "$t" -1 -max_total_time="${CI_FUZZ_SECONDS:-5}"
        done ;;
    *) sed -n '2,17p' "$0"; exit 2 ;;
esac
