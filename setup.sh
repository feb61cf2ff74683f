#!/usr/bin/env bash
# One-time set-up on a fresh machine: system packages, a Python 3.12 virtual environment in
# .venv, and mgdrake installed in editable mode with its development extras.
#
#   ./setup.sh
#
# Re-running it is safe and quick: it only installs what is missing.
set -euo pipefail
cd "$(dirname "$0")"

# EGL/Mesa let Drake's VTK renderer run headless; open3d needs libusb.
SYSTEM_PACKAGES=(libegl1 libegl-mesa0 libgl1-mesa-dri libusb-1.0-0)
missing=()
for pkg in "${SYSTEM_PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: installing system packages: ${missing[*]}"
  SUDO=""
  [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi
# Headless Chromium opens the Meshcat HTML recordings in the browser test. Optional on a
# workstation, where only that test is then skipped (with its reason); in CI (CI=1, as .ci/run
# sets) that test fails without it.
if ! command -v chromium >/dev/null 2>&1; then
  echo "setup: installing chromium (for the browser test)"
  SUDO=""
  [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  { $SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq \
      --no-install-recommends chromium; } || echo "setup: warning: chromium not installed; the browser test will be skipped (and fail in CI)"
fi

# Drake 1.58 needs Python >= 3.12 (on 3.11 pip silently picks drake 1.51).
find_python() {
  for candidate in "${PYTHON:-}" python3.12 python3.13 \
      "$HOME"/.pyenv/versions/3.12*/bin/python3.12 /usr/bin/python3.12 /usr/local/bin/python3.12; do
    [ -n "$candidate" ] || continue
    if command -v "$candidate" >/dev/null 2>&1 && \
       "$candidate" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 12) else 1)' 2>/dev/null; then
      echo "$candidate"; return 0
    fi
  done
  return 1
}
if [ ! -x .venv/bin/python ]; then
  PY=$(find_python) || { echo "setup: Python >= 3.12 not found; install it or set PYTHON=/path/to/python3.12" >&2; exit 1; }
  echo "setup: creating .venv with $PY"
  "$PY" -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e '.[dev]'
.venv/bin/python -c "import importlib.metadata as m, pydrake, torch, open3d, coacd; print('setup: ok: drake', m.version('drake'), 'torch', torch.__version__)"
