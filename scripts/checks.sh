# One line per check, for scripts/lint-deploy.sh and scripts/check-monitoring.sh
# (sourced, not run): `pass NAME WHAT`, `fail NAME WHAT [DETAILS]` (details
# indented under it), and `checks_summary NAME`, which prints the count and
# returns 1 if any failed.
fails=0
checks=0
pass() { checks=$((checks + 1)); printf 'PASS  %-34s %s\n' "$1" "$2"; }
fail() {
    checks=$((checks + 1)); fails=$((fails + 1))
    printf 'FAIL  %-34s %s\n' "$1" "$2"
    if [ -n "${3:-}" ]; then printf '%s\n' "$3" | sed 's/^/      | /'; fi
}
checks_summary() {
    echo "$1: $checks checks, $((checks - fails)) passed, $fails failed"
    [ "$fails" -eq 0 ]
}
