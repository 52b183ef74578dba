#!/usr/bin/env bash
# Create the MediaPipe detector environment at ~/.smartmocap-mediapipe, the default location
# `smartmocap detect` looks in (smartmocap/detect/mediapipe_backend.py DEFAULT_PYTHON), with
# mediapipe==0.10.21 (it pins numpy<2, so it cannot share the project's venv; docs/DETECT.md).
# Also `make detector`. Does nothing when that environment already imports mediapipe. On any
# failure (no python3 or venv module, no network, no wheel for this Python: 0.10.21 has wheels for
# CPython 3.9-3.12) it says why, removes what it created and exits 0; the real-detector test in
# tests/test_detect.py then skips. PYTHON picks the interpreter that creates the venv (python3).
set -u

ENV_DIR="${HOME:-}/.smartmocap-mediapipe"
SPEC="mediapipe==0.10.21"
PY="${PYTHON:-python3}"
CHECK="import mediapipe as mp; mp.solutions.pose; print(mp.__version__)"

say() { echo "install_mediapipe: $*"; }

if [ -z "${HOME:-}" ]; then
    say "HOME is not set; cannot place ~/.smartmocap-mediapipe (the real-detector test will skip)"
    exit 0
fi
if [ -x "$ENV_DIR/bin/python" ] && v=$("$ENV_DIR/bin/python" -c "$CHECK" 2>/dev/null); then
    say "mediapipe $v is already installed in $ENV_DIR"
    exit 0
fi

start=$(date +%s)
created=0
log=$(mktemp)
fail() {
    say "$1 (the real-detector test will skip)"
    [ -s "$log" ] && tail -n 5 "$log" | sed 's/^/    /'
    rm -f "$log"
    [ "$created" -eq 1 ] && rm -rf "$ENV_DIR"
    exit 0
}

if ! command -v "$PY" >/dev/null 2>&1; then
    fail "$PY not found"
fi
if [ ! -x "$ENV_DIR/bin/python" ]; then
    [ -e "$ENV_DIR" ] || created=1
    "$PY" -m venv "$ENV_DIR" >"$log" 2>&1 || fail "'$PY -m venv $ENV_DIR' failed"
fi
"$ENV_DIR/bin/python" -m pip install --quiet --disable-pip-version-check "$SPEC" >"$log" 2>&1 \
    || fail "'pip install $SPEC' failed ($("$ENV_DIR/bin/python" -V 2>&1))"
v=$("$ENV_DIR/bin/python" -c "$CHECK" 2>"$log") || fail "mediapipe was installed but does not import"
rm -f "$log"
say "mediapipe $v installed in $ENV_DIR ($(du -sh "$ENV_DIR" 2>/dev/null | cut -f1), $(($(date +%s) - start)) s)"
exit 0
