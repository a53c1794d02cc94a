#!/usr/bin/env bash
# A real install, as a new user would do it: build the wheel (`pip wheel .`), check what it
# carries, install it with the sim extra into a fresh virtual environment, and run the commands
# from an empty temporary directory. Called by tools/run_tests.sh; about 3 minutes (the wheel build
# compiles the C++ core, both variants).
#
#   bash tools/check_wheel.sh     # AGPT_KEEP_WHEEL=DIR keeps the wheel; AGPT_WHEEL=FILE tests that one
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
ROOT=$(pwd)
say() { printf '\033[1m[agpt]\033[0m %s\n' "$*"; }
die() { printf '[agpt] wheel check failed: %s\n' "$*" >&2; exit 1; }

PY=${PYTHON:-python3}
TMP=$(mktemp -d "${TMPDIR:-/tmp}/agpt-wheel.XXXXXX")
trap 'rm -rf "$TMP"' EXIT
t0=$(date +%s)

if [ -n "${AGPT_WHEEL:-}" ]; then
  WHL=$AGPT_WHEEL  # a wheel built before (skips the build)
else
  say "building the wheel (pip wheel .; build tree in $TMP/build)"
  "$PY" -m pip wheel --disable-pip-version-check -q --no-deps -w "$TMP/dist" \
    -Cbuild-dir="$TMP/build" "$ROOT" >"$TMP/wheel.log" 2>&1 \
    || { tail -40 "$TMP/wheel.log"; die "pip wheel"; }
  WHL=$(ls "$TMP"/dist/agpt-*.whl)
fi
t_build=$(( $(date +%s) - t0 ))

# What the wheel carries: the package (with its models) and its metadata; no tests, data or build.
"$PY" - "$WHL" <<'EOF' || die "wheel contents"
import sys, zipfile
path = sys.argv[1]
names = zipfile.ZipFile(path).namelist()
bad = [n for n in names if not (n.startswith("agpt/") or n.split("/")[0].endswith(".dist-info"))]
bad += [n for n in names if {"tests", "build", "__pycache__"} & set(n.split("/"))]
bad += [n for n in names if n.endswith((".parquet", ".o", ".a", ".cmake", "CMakeCache.txt"))]
assert not bad, f"unexpected files in the wheel: {bad[:10]}"
for need in ("agpt/models/stability.safetensors", "agpt/models/initial_grasp.safetensors",
             "agpt/models/adaptation.safetensors", "agpt/models/learned_grip.safetensors",
             "agpt/models/paper/stability.safetensors",
             "agpt/models/paper/adaptation.safetensors",
             "agpt/models/paper/initial_grasp.safetensors", "agpt/eval/slip_servo_tuned.json",
             "agpt/sim/objects/test_objects.toml"):
    assert need in names, f"{need} missing from the wheel"
assert any(n.startswith("agpt/_core.") and n.endswith(".so") for n in names), "no compiled core"
import os
print(f"wheel {os.path.basename(path)}: {os.path.getsize(path) / 2**20:.2f} MiB, {len(names)} files")
EOF
if [ -n "${AGPT_KEEP_WHEEL:-}" ]; then mkdir -p "$AGPT_KEEP_WHEEL" && cp "$WHL" "$AGPT_KEEP_WHEEL"/; fi

say "installing it with the sim extra into a fresh venv"
"$PY" -m venv "$TMP/venv"
V="$TMP/venv/bin"
"$V/python" -m pip install --disable-pip-version-check -q "$WHL[sim]" >"$TMP/install.log" 2>&1 \
  || { tail -40 "$TMP/install.log"; die "pip install"; }
mkdir "$TMP/work"
cd "$TMP/work"  # not the checkout: its agpt/ must not shadow the installed one
SITE=$("$V/python" -c 'import agpt, os; print(os.path.dirname(agpt.__file__))')
case "$SITE" in "$TMP/venv/"*) ;; *) die "agpt imported from $SITE, not the fresh venv" ;; esac
before=$(find "$SITE" -type f -not -name '*.pyc' | sort | md5sum)
t_install=$(( $(date +%s) - t0 - t_build ))

say "running from $TMP/work"
"$V/agpt-controller" --duration 4 >"$TMP/controller.log" 2>&1 \
  || { tail -20 "$TMP/controller.log"; die "agpt-controller --duration 4"; }
[ -d runs ] || die "agpt-controller did not write runs/ under the working directory"
"$V/agpt-controller" --self-check >"$TMP/selfcheck.log" 2>&1 \
  || { tail -20 "$TMP/selfcheck.log"; die "agpt-controller --self-check"; }
"$V/agpt-eval" run --object pill_box --seeds 1 --suite-seeds 0 --out "$TMP/work/eval" \
  >"$TMP/eval.log" 2>&1 || { tail -20 "$TMP/eval.log"; die "agpt-eval run"; }
[ -f "$TMP/work/eval/results.json" ] || die "agpt-eval wrote no results.json"
"$V/agpt-train" --help >/dev/null || die "agpt-train --help"
"$V/agpt-dataset" build --help >/dev/null || die "agpt-dataset build --help"
after=$(find "$SITE" -type f -not -name '*.pyc' | sort | md5sum)
[ "$before" = "$after" ] || die "a command wrote into the installed package"
t_run=$(( $(date +%s) - t0 - t_build - t_install ))
say "wheel check passed: build ${t_build} s, install ${t_install} s, commands ${t_run} s"
