#!/usr/bin/env bash
# Coverage-guided fuzzing of plpp's request parsers with AFL++ (cargo-afl,
# stable toolchain). usage: fuzz/run.sh [TARGET|all] [SECONDS per target]
# Defaults: all targets, 600 s each, one after another. Findings (crashes,
# hangs) are copied to fuzz/regressions/TARGET/, which tests/fuzz_corpus.rs
# replays in CI; the script exits 1 when there are any.
set -euo pipefail
cd "$(dirname "$0")"
target=${1:-all}
secs=${2:-600}
targets=(calib_text calib_json scan depth image multipart rest_json protobuf)
[[ $target == all ]] || targets=("$target")

command -v cargo-afl >/dev/null || cargo install cargo-afl --locked
# builds AFL++ once per toolchain; refuses (harmlessly) when already built
cargo afl config --build >/dev/null 2>&1 || true
cargo afl build --release

export AFL_NO_UI=1 AFL_SKIP_CPUFREQ=1 AFL_I_DONT_CARE_ABOUT_MISSING_CRASHES=1 AFL_NO_AFFINITY=1
found=0
for t in "${targets[@]}"; do
  rm -rf "out/$t"; mkdir -p out
  # -m: 2 GiB of address space; an allocation the input's size does not
  # justify fails and aborts, which AFL reports as a crash.
  cargo afl fuzz -V "$secs" -m 2048 -t 5000 -i "corpus/$t" -o "out/$t" \
    -- target/release/plpp-fuzz "$t" >"out/$t.log" 2>&1 || true
  stats="out/$t/default/fuzzer_stats"
  get() { awk -v k="$1" '$1 == k { print $3 }' "$stats"; }
  echo "$t: execs_done=$(get execs_done) execs_per_sec=$(get execs_per_sec) corpus=$(get corpus_count) edges_found=$(get edges_found)/$(get total_edges) crashes=$(get saved_crashes) hangs=$(get saved_hangs) run_time_s=$(get run_time)"
  for kind in crashes hangs; do
    for f in "out/$t/default/$kind"/id:*; do
      [[ -e $f ]] || continue
      mkdir -p "regressions/$t"
      cp "$f" "regressions/$t/$kind-$(basename "$f" | cut -d, -f1 | tr -d :)"
      found=1
    done
  done
done
exit $found
