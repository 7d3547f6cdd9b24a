#!/usr/bin/env bash
# Set up (or bring up to date) everything the project needs, inside the repo only:
#   1. .venv (python3 -m venv) if missing
#   2. pip install -r requirements.txt -r requirements-marl.txt -c constraints.txt - only when one changed
#   3. fix the build-machine paths baked into the ROS wheels' CMake files (see ENVIRONMENT.md)
#   4. colcon build of ros_ws (jam_interfaces + the ament_python packages) - only when a
#      package's files changed
# Safe to run again and again; a run with nothing to do takes well under a second.
# Environment: PYTHON=<interpreter> picks the python that creates the venv (default python3);
# JAM_FORCE_BUILD=1 forces the colcon build.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
VENV="$ROOT/.venv"
PY="$VENV/bin/python"
WS="$ROOT/ros_ws"
PACKAGES=(jam_interfaces jam_sim jam_agent jam_bag jam_training)

log() { printf '[setup] %s\n' "$*" >&2; }

hash_stdin() { sha256sum | cut -d' ' -f1; }

# --- 1. venv -------------------------------------------------------------------------
if [ ! -x "$PY" ]; then
    log "creating virtualenv $VENV"
    "${PYTHON:-python3}" -m venv "$VENV"
fi
# One setup at a time (e.g. two test runs started together): the rest wait here.
exec 9>"$VENV/.jam-setup.lock"
flock 9
# colcon must never crawl into the venv (it holds a whole ROS prefix).
[ -e "$VENV/COLCON_IGNORE" ] || touch "$VENV/COLCON_IGNORE"

# --- 2. pinned Python packages -------------------------------------------------------
pip_stamp="$VENV/.jam-pip-stamp"
pip_hash="$(cat requirements.txt requirements-marl.txt constraints.txt | hash_stdin)"
if [ "$(cat "$pip_stamp" 2>/dev/null || true)" != "$pip_hash" ]; then
    log "installing requirements.txt and requirements-marl.txt (constraints.txt) into .venv"
    "$PY" -m pip install --no-input -r requirements.txt -r requirements-marl.txt -c constraints.txt
    printf '%s\n' "$pip_hash" > "$pip_stamp"
fi

# --- 3. path rewrite in the wheels' CMake exports (idempotent) -----------------------
WHEEL_PY_INCLUDE=/opt/python/cp311-cp311/include/python3.11
WHEEL_NP_INCLUDE=/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include
if grep -rlqF -e "$WHEEL_PY_INCLUDE" -e "$WHEEL_NP_INCLUDE" "$VENV/share" 2>/dev/null; then
    read -r py_include np_include < <("$PY" -c \
        'import os, sysconfig, numpy; print(*(os.path.realpath(p) for p in (sysconfig.get_paths()["include"], numpy.get_include())))')
    log "rewriting wheel include paths -> $py_include, $np_include"
    grep -rlZF -e "$WHEEL_PY_INCLUDE" -e "$WHEEL_NP_INCLUDE" "$VENV/share" |
        xargs -0 sed -i -e "s#$WHEEL_PY_INCLUDE#$py_include#g" -e "s#$WHEEL_NP_INCLUDE#$np_include#g"
fi

# --- 4. colcon build -----------------------------------------------------------------
# ros_ws/src holds relative symlinks to the package dirs at the repo root (colcon follows them).
mkdir -p "$WS/src"
for pkg in "${PACKAGES[@]}"; do
    [ -L "$WS/src/$pkg" ] || ln -sfn "../../$pkg" "$WS/src/$pkg"
done

CMAKE_ARGS=(-DPython3_EXECUTABLE="$PY" -DCMAKE_BUILD_TYPE=Release -DBUILD_TESTING=OFF)
build_stamp="$WS/install/.jam-build-stamp"
# Everything that goes into the install space: all package files (not caches), the pip state,
# this script and the build arguments. The stamp lives in install/, so deleting install/ forces a build.
build_hash="$(
    {
        printf '%s\n' "$pip_hash" "${CMAKE_ARGS[*]}"
        sha256sum scripts/setup.sh
        find "${PACKAGES[@]}" \( -name __pycache__ -o -name '*.egg-info' -o -name .pytest_cache \) \
            -prune -o -type f -print0 | LC_ALL=C sort -z | xargs -0 sha256sum
    } | hash_stdin
)"
if [ -n "${JAM_FORCE_BUILD:-}" ] || [ ! -f "$WS/install/setup.bash" ] ||
    [ "$(cat "$build_stamp" 2>/dev/null || true)" != "$build_hash" ]; then
    log "colcon build in ros_ws (its WARNING that .venv has no local_setup.* files is expected)"
    (
        cd "$WS"
        # colcon never deletes files from an install space; rebuild the (fast, <1 s) Python
        # packages from scratch so that a removed module or preset does not linger there.
        for pkg in "${PACKAGES[@]}"; do
            [ "$pkg" = jam_interfaces ] || rm -rf "build/$pkg" "install/$pkg"
        done
        # Build against the venv's ROS prefix only: drop any overlay a sourced env.sh added.
        unset COLCON_PREFIX_PATH PYTHONPATH
        export VIRTUAL_ENV="$VENV"
        export PATH="$VENV/bin:$PATH"
        export AMENT_PREFIX_PATH="$VENV" CMAKE_PREFIX_PATH="$VENV"
        "$VENV/bin/colcon" build --base-paths src --cmake-args "${CMAKE_ARGS[@]}"
    )
    printf '%s\n' "$build_hash" > "$build_stamp"
fi
log "ok (source env.sh to use the workspace)"
