#!/usr/bin/env bash
# The monitoring files of docker/monitoring/, offline:
#
#   promtool check rules   rules.yml (syntax, PromQL, templates)
#   promtool test rules    rules_test.yml (series that fire, series that do not)
#   promtool check config  prometheus.yml (the compose Prometheus; its rule file)
#   dashboard.json         parses as JSON, every panel has a query
#
# That the metrics they name exist is tests/e2e/monitoring_names.rs (cargo test).
# promtool: the one on PATH, else from Debian's prometheus package, unpacked
# (not installed: no daemon) by scripts/unpack-deb.sh into
# ${PLPP_CACHE:-~/.cache/plpp}/deb/prometheus. Where it cannot be had (no
# apt, no network) the promtool checks print SKIPPED and why; the rest runs.
# One line per check; exits 1 if any failed.
set -uo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
M=$ROOT/docker/monitoring
# shellcheck source=scripts/checks.sh
. "$ROOT/scripts/checks.sh"

PROMTOOL=${PLPP_PROMTOOL:-}
why=
if [ -z "$PROMTOOL" ]; then
    if command -v promtool >/dev/null; then
        PROMTOOL=$(command -v promtool)
    elif dir=$("$ROOT/scripts/unpack-deb.sh" prometheus 2>"${TMPDIR:-/tmp}/plpp-unpack-prometheus.log" | tail -n1) \
        && [ -x "$dir/usr/bin/promtool" ]; then
        PROMTOOL=$dir/usr/bin/promtool
    else
        why=$(tail -n2 "${TMPDIR:-/tmp}/plpp-unpack-prometheus.log" | tr '\n' ' ')
    fi
    rm -f "${TMPDIR:-/tmp}/plpp-unpack-prometheus.log"
fi

cd "$M" || exit 2
if [ -n "$PROMTOOL" ]; then
    echo "check-monitoring: $("$PROMTOOL" --version 2>&1 | head -1)"
    if out=$("$PROMTOOL" check rules rules.yml 2>&1); then
        pass "promtool check rules" "$(grep -o 'SUCCESS: [0-9]* rules found' <<<"$out")"
    else
        fail "promtool check rules" "rules.yml" "$out"
    fi
    if out=$("$PROMTOOL" test rules rules_test.yml 2>&1); then
        pass "promtool test rules" "rules_test.yml: $(grep -c '^ *- eval_time' rules_test.yml) alert checks, $(grep -c '^  - interval' rules_test.yml) test groups"
    else
        fail "promtool test rules" "rules_test.yml" "$out"
    fi
    # The config names the rule file at its path in the image; check a copy
    # that points at the checkout's.
    tmp=$(mktemp -d)
    sed "s#/etc/prometheus/rules.yml#$M/rules.yml#" prometheus.yml >"$tmp/prometheus.yml"
    if out=$("$PROMTOOL" check config "$tmp/prometheus.yml" 2>&1); then
        pass "promtool check config" "prometheus.yml: $(grep -o 'SUCCESS: [0-9]* rules found' <<<"$out")"
    else
        fail "promtool check config" "prometheus.yml" "$out"
    fi
    rm -rf "$tmp"
else
    echo "SKIPPED promtool check rules / test rules / check config: no promtool on PATH and Debian's prometheus package could not be unpacked (${why:-no reason given}); set PLPP_PROMTOOL=PATH to use another"
fi

if out=$(python3 - dashboard.json 2>&1 <<'PY'
import json, sys
d = json.load(open(sys.argv[1]))
panels = d["panels"]
empty = [p["title"] for p in panels if not any(t.get("expr") for t in p.get("targets", []))]
if empty:
    sys.exit(f"panels without a query: {empty}")
print(f"{len(panels)} panels, {sum(len(p['targets']) for p in panels)} queries")
PY
); then
    pass "dashboard.json" "$out"
else
    fail "dashboard.json" "not a dashboard" "$out"
fi

checks_summary check-monitoring
