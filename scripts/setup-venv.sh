#!/usr/bin/env bash
# Create (once) and reuse a Python venv from a pinned requirements file:
#
#   scripts/setup-venv.sh NAME REQUIREMENTS IMPORTS
#
# Location: ${PLPP_CACHE:-$HOME/.cache/plpp}/NAME. Idempotent: re-running is
# cheap when REQUIREMENTS did not change (its sha256 is stamped in the venv).
# IMPORTS (comma-separated modules) are imported once after installing and
# their versions printed. Prints the venv's python path on the last line of
# stdout. Used by setup-model-env.sh and setup-onnx-env.sh.
set -euo pipefail
NAME=${1:?usage: setup-venv.sh NAME REQUIREMENTS IMPORTS}
REQ=${2:?usage: setup-venv.sh NAME REQUIREMENTS IMPORTS}
IMPORTS=${3:?usage: setup-venv.sh NAME REQUIREMENTS IMPORTS}
CACHE="${PLPP_CACHE:-$HOME/.cache/plpp}"
VENV="$CACHE/$NAME"
STAMP="$VENV/.requirements.sha256"
PY="${PYTHON:-python3}"

mkdir -p "$CACHE"
want="$(sha256sum "$REQ" | cut -d' ' -f1)"
if [ -x "$VENV/bin/python" ] && [ -f "$STAMP" ] && [ "$(cat "$STAMP")" = "$want" ]; then
    echo "$NAME up to date: $VENV" >&2
    echo "$VENV/bin/python"
    exit 0
fi
if [ ! -x "$VENV/bin/python" ]; then
    echo "creating $VENV" >&2
    "$PY" -m venv "$VENV"
fi
"$VENV/bin/python" -m pip install --disable-pip-version-check -q --upgrade pip >&2
"$VENV/bin/python" -m pip install --disable-pip-version-check --progress-bar off -r "$REQ" >&2
"$VENV/bin/python" - "$IMPORTS" >&2 <<'PYEOF'
import importlib, sys
for name in sys.argv[1].split(","):
    print(name, getattr(importlib.import_module(name), "__version__", "?"))
PYEOF
echo "$want" > "$STAMP"
echo "$VENV/bin/python"
