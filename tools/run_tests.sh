#!/usr/bin/env bash
# The whole test suite: lint, format, types, C++ tests, Python tests, and a wheel installed into a
# fresh venv and run from a temporary directory (AGPT_SKIP_WHEEL_CHECK=1 skips that last step).
# Called by bootstrap.sh test inside the project's virtual environment.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
say() { printf '\033[1m[agpt]\033[0m %s\n' "$*"; }

say "ruff check"
ruff check agpt tests tools
say "ruff format --check"
ruff format --check agpt tests tools
say "mypy agpt"
mypy agpt
say "lint-imports (the layering of docs/architecture.md, contracts in pyproject.toml)"
# -S: without the site hooks the editable install's import hook is not loaded (it also maps the
# checkout root into the package), so the graph is built from agpt/ alone; PYTHONPATH gives the
# checkout first, then the environment's packages.
PYTHONPATH=".:$(python -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')" \
  python -S "$(command -v lint-imports)"

say "C++ core tests (ctest)"
cmake -S . -B build/ctest -DAGPT_BUILD_TESTS=ON -DAGPT_BUILD_PYTHON=OFF -DAGPT_BUILD_COMPAT=OFF \
  -DCMAKE_BUILD_TYPE=Release >build/ctest.configure.log 2>&1 \
  || { cat build/ctest.configure.log; exit 1; }
cmake --build build/ctest -j "$(nproc)" >build/ctest.build.log 2>&1 \
  || { tail -50 build/ctest.build.log; exit 1; }
ctest --test-dir build/ctest --output-on-failure

say "pytest"
python -m pytest "$@"

if [ "${AGPT_SKIP_WHEEL_CHECK:-0}" != 1 ]; then
  say "wheel check (pip wheel ., fresh venv, commands from a temporary directory)"
  bash tools/check_wheel.sh
fi
