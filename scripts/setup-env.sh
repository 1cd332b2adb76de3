# Sourced by the README's commands: creates or updates the virtual environment and sets the
# environment variables npmo needs. Idempotent; reinstalls only when pyproject.toml changed.
# The scripts that source it fail fast (errexit, nounset, pipefail); an interactive shell that
# sources it keeps its own options, and a failed set-up returns instead of closing it.
[[ $- == *i* ]] || set -euo pipefail
NPMO_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
export NPMO_ROOT
VENV="$NPMO_ROOT/.venv"
_npmo_install() (
set -euo pipefail
PY="${NPMO_PYTHON:-python3.11}"
command -v "$PY" >/dev/null 2>&1 || PY=python3
if ! "$PY" -c 'import sys; assert sys.version_info[:2] == (3, 11)' 2>/dev/null; then
  echo "npmo needs Python 3.11 (found $("$PY" --version 2>&1)); set NPMO_PYTHON to a 3.11 interpreter" >&2
  exit 2
fi
if ! "$PY" -c 'import venv, ensurepip' 2>/dev/null; then
  echo "installing python3-venv (Debian)" >&2
  apt-get update -qq && apt-get install -y -qq python3-venv >/dev/null
fi
# Headless rendering for MuJoCo (EGL on Mesa) and libusb for open3d's import; installed once
# from Debian when missing.
DEB_PACKAGES="libegl1 libegl-mesa0 libgl1-mesa-dri libgbm1 libusb-1.0-0"
missing=""
for pkg in $DEB_PACKAGES; do dpkg -s "$pkg" >/dev/null 2>&1 || missing="$missing $pkg"; done
if [ -n "$missing" ]; then
  echo "npmo: installing Debian packages:$missing" >&2
  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $missing >/dev/null
fi
STAMP="$VENV/.npmo-installed"
WANT="$(cat "$NPMO_ROOT/pyproject.toml" "$NPMO_ROOT/constraints.txt" | sha256sum | cut -d' ' -f1)"
if [ ! -x "$VENV/bin/python" ]; then
  "$PY" -m venv "$VENV"
fi
if [ ! -f "$STAMP" ] || [ "$(cat "$STAMP")" != "$WANT" ]; then
  echo "npmo: installing Python dependencies into .venv (first run takes a minute)" >&2
  "$VENV/bin/python" -m pip install -q --upgrade pip >/dev/null 2>&1 || true
  # pyproject.toml's ranges, at the exact versions measured here (constraints.txt)
  "$VENV/bin/python" -m pip install -q -e "$NPMO_ROOT[test]" -c "$NPMO_ROOT/constraints.txt" 2>&1 | grep -v "^WARNING: Location" >&2 || true
  "$VENV/bin/python" -c 'import npmo.policies, numba, yaml, gymnasium, mujoco, placo, pinocchio, open3d, cv2, scipy, rerun, rtde_control, rtde_receive, ray' || { echo "npmo: dependency install failed" >&2; exit 1; }
  echo "$WANT" > "$STAMP"
fi
)
if ! _npmo_install; then
  unset -f _npmo_install
  echo "npmo: set-up failed (see above)" >&2
  return 1 2>/dev/null || exit 1
fi
unset -f _npmo_install
export PATH="$VENV/bin:$PATH"
# Compiled kernels are cached beside the sources; planners use one CPU thread by design.
export NUMBA_NUM_THREADS="${NUMBA_NUM_THREADS:-1}"
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}"
export MPLBACKEND="${MPLBACKEND:-Agg}"
export MUJOCO_GL="${MUJOCO_GL:-egl}"
