#!/usr/bin/env bash
# The workspace set-up behind scripts/setup: .venv with the pinned packages, the rosidl wheel fix, colcon build.
#
# Usage: scripts/setup [--force]   (scripts/setup --help)
#   Re-runs only what is stale: requirements.txt changed -> reinstall; files under src/ changed
#   -> rebuild. --force redoes every step. Every other script calls this first.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
VENV="$ROOT/.venv"
STAMPS="$ROOT/.setup-stamps"
FORCE=0
[[ "${1:-}" == "--force" ]] && FORCE=1

step=""
fail() {
  echo "scripts/setup: step '$step' failed." >&2
  case "$step" in
    venv) echo "  Needs Python 3.11 with venv (set GDPSR_PYTHON=/path/to/python3.11)." \
               "Retry: rm -rf .venv && scripts/setup" >&2 ;;
    install) echo "  pip could not install requirements.txt (registry reachable?)." \
                  "Retry: scripts/setup --force" >&2 ;;
    fix-rosidl) echo "  Could not rewrite the wheels' cmake include paths. Retry: scripts/setup --force" >&2 ;;
    build) echo "  colcon build failed; see log/latest_build/ and the output above." \
                "Retry: rm -rf build install && scripts/setup" >&2 ;;
  esac
  exit 1
}
trap fail ERR

log() { printf '[setup] %s\n' "$*" >&2; }
mkdir -p "$STAMPS"

# ---- 1. virtual environment -------------------------------------------------------------
step=venv
if [[ ! -x "$VENV/bin/python" ]]; then
  PY="${GDPSR_PYTHON:-}"
  if [[ -z "$PY" ]]; then
    for cand in python3.11 python3; do
      if command -v "$cand" >/dev/null 2>&1 \
        && "$cand" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))'; then
        PY="$(command -v "$cand")"; break
      fi
    done
  fi
  [[ -n "$PY" ]] || { echo "scripts/setup: Python 3.11 not found" >&2; false; }
  log "creating .venv with $PY"
  "$PY" -m venv "$VENV"
  rm -f "$STAMPS/requirements.sha256"
fi

# ---- 2. pinned packages -------------------------------------------------------------------
step=install
req_hash="$(sha256sum requirements.txt | cut -d' ' -f1)"
if [[ $FORCE == 1 || "$(cat "$STAMPS/requirements.sha256" 2>/dev/null)" != "$req_hash" ]]; then
  log "installing pinned packages (requirements.txt)"
  "$VENV/bin/python" -m pip install --disable-pip-version-check -q -r requirements.txt 2>&1 \
    | { grep -v 'is ignored: it is neither a file nor a directory' || true; }
  [[ ${PIPESTATUS[0]} == 0 ]] || false
  echo "$req_hash" > "$STAMPS/requirements.sha256"
  rm -f "$STAMPS/rosidl-fix.done" "$STAMPS/src.sha256"
fi

# ---- 3. repair the wheels' baked-in include paths ----------------------------------------
step=fix-rosidl
if [[ $FORCE == 1 || ! -f "$STAMPS/rosidl-fix.done" ]]; then
  "$VENV/bin/python" "$ROOT/workspace/fix_rosidl_cmake.py" "$VENV"
  touch "$STAMPS/rosidl-fix.done"
fi

# ---- 4. colcon build ------------------------------------------------------------------------
step=build
src_hash="$( (find src -type f ! -path '*/__pycache__/*' ! -name '*.pyc' -print0 \
  | sort -z | xargs -0 sha256sum; sha256sum requirements.txt) | sha256sum | cut -d' ' -f1)"
if [[ $FORCE == 1 || ! -f install/setup.bash \
      || "$(cat "$STAMPS/src.sha256" 2>/dev/null)" != "$src_hash" ]]; then
  log "building the workspace (colcon build)"
  # shellcheck disable=SC1091
  source "$VENV/bin/activate"
  export AMENT_PREFIX_PATH="$VENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
  export CMAKE_PREFIX_PATH="$VENV${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}"
  export PYTHONWARNINGS="ignore"
  build_log="$STAMPS/colcon-build.log"
  if ! colcon --log-base "$ROOT/log" build --base-paths src --build-base "$ROOT/build" \
      --install-base "$ROOT/install" --event-handlers console_direct- console_cohesion+ \
      --cmake-args -DPython3_EXECUTABLE="$VENV/bin/python" -DBUILD_TESTING=OFF \
      > "$build_log" 2>&1; then
    tail -n 60 "$build_log" >&2
    false
  fi
  grep -E '^Summary:' "$build_log" | sed 's/^/[setup] /' >&2 || true
  echo "$src_hash" > "$STAMPS/src.sha256"
fi
trap - ERR
log "ready"
