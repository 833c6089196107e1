# Step reporting shared by docker/build-local.sh and docker/compose-local.sh
# (sourced, not run): PASS/FAIL lines, a summary, timing helpers. The
# sourcing script sets STEPS_NAME (its name in the summary line).
RESULTS=()
FAILS=0
step() { echo; echo "== $(date +%T) $*"; }
pass() { RESULTS+=("PASS  $1: $2"); echo "PASS  $1: $2"; }
fail() { RESULTS+=("FAIL  $1: $2"); FAILS=$((FAILS + 1)); echo "FAIL  $1: $2"; }
summary() {
    echo
    echo "== summary"
    printf '%s\n' "${RESULTS[@]}"
    echo "${STEPS_NAME:-steps}: ${#RESULTS[@]} steps, $FAILS failed"
}
die() { fail "$1" "$2"; summary; exit 1; }
now() { date +%s.%N; }
secs() { python3 -c "import sys; print(f'{float(sys.argv[2]) - float(sys.argv[1]):.1f}')" "$1" "$2"; }
