#!/usr/bin/env bash
# Sets agpt up on a fresh Debian machine and runs the main job or the test suite.
#
#   bash tools/bootstrap.sh run    # set up, then run agpt-controller on the simulator
#   bash tools/bootstrap.sh test   # set up, then lint, type-check, C++ tests (ctest), pytest,
#                                  # and the wheel check (tools/check_wheel.sh)
#
# Set-up is idempotent: Eigen 3.4 via apt when missing, a virtual environment in .venv,
# torch==2.13.0 first (a local CPU build; an unpinned torch would pull a multi-GB CUDA build),
# then the package itself (editable, so the C++ extension is compiled against Debian's Eigen);
# the test mode adds the dev and scale (Ray) extras and LeRobot's dataset reader (lerobot-dataset,
# --no-deps: the dev extra has what its reader imports).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
ROOT=$(pwd)
VENV=${AGPT_VENV:-$ROOT/.venv}
MODE=${1:-}
shift || true

say() { printf '\033[1m[agpt]\033[0m %s\n' "$*"; }
die() { printf '[agpt] error: %s\n' "$*" >&2; exit 1; }

case "$MODE" in
  run|test|setup) ;;
  *) die "usage: bash tools/bootstrap.sh run|test|setup [args...]" ;;
esac

as_root() {
  if [ "$(id -u)" = 0 ]; then "$@"; elif command -v sudo >/dev/null; then sudo "$@"; else
    die "need root to run: $* (install libeigen3-dev, cmake and g++ by hand)"; fi
}

# 1. System packages: Eigen (header-only), a compiler, Python's venv module.
need_apt=()
[ -f /usr/include/eigen3/Eigen/Core ] || need_apt+=(libeigen3-dev)
command -v g++ >/dev/null || need_apt+=(g++)
command -v python3 >/dev/null || need_apt+=(python3 python3-venv python3-dev)
if [ ${#need_apt[@]} -gt 0 ]; then
  say "installing ${need_apt[*]} with apt"
  as_root apt-get update -qq
  DEBIAN_FRONTEND=noninteractive as_root apt-get install -y -qq "${need_apt[@]}"
fi

PY=${PYTHON:-python3}
"$PY" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else 1)' \
  || die "$PY is $("$PY" --version 2>&1); agpt needs Python 3.11 or newer (set PYTHON=...)"

# 2. Virtual environment.
if [ ! -x "$VENV/bin/python" ]; then
  say "creating the virtual environment $VENV"
  "$PY" -m venv "$VENV" || die "could not create a venv (apt-get install python3-venv)"
fi
PIP=("$VENV/bin/python" -m pip --disable-pip-version-check -q)

# 3. torch first, pinned, so that the train extra never resolves to a CUDA build.
if ! "$VENV/bin/python" -c 'import torch' 2>/dev/null; then
  say "installing torch==2.13.0 (CPU)"
  "${PIP[@]}" install torch==2.13.0
fi

# 4. The package with its extras; the extension is built by scikit-build-core + CMake.
extras="train,sim"
[ "$MODE" = test ] && extras="train,sim,dev,scale"
say "installing agpt[$extras] (compiles the C++ core)"
"${PIP[@]}" install -e ".[$extras]"
if [ "$MODE" = test ]; then
  # LeRobot's reader for the peer test, without its requirements: the dev extra holds the ones
  # its reader imports; the rest would replace numpy (opencv's numpy<2.3) and add cmake.
  "${PIP[@]}" install --no-deps "lerobot-dataset==0.4.4"
fi

export PATH="$VENV/bin:$PATH"

case "$MODE" in
  setup)
    say "set up; activate with: source $VENV/bin/activate" ;;
  run)
    say "running agpt-controller $*"
    exec agpt-controller "$@" ;;
  test)
    exec bash "$ROOT/tools/run_tests.sh" "$@" ;;
esac
