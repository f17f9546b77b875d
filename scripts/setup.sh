#!/usr/bin/env bash
# Set up viewbench in ./.venv: system GL libraries (as root), then pinned Python packages.
# Idempotent: `make` calls it only when pyproject.toml is newer than the last install.
set -euo pipefail
cd "$(dirname "$0")/.."

# libassimp5: the Open Asset Import Library, which pyassimp reads game meshes with
APT_PACKAGES="libegl1 libegl-mesa0 libgl1-mesa-dri libglx-mesa0 libosmesa6 libassimp5"
missing=""
for package in $APT_PACKAGES; do
  dpkg -s "$package" >/dev/null 2>&1 || missing="$missing $package"
done
if [ -n "$missing" ]; then
  if [ "$(id -u)" = 0 ]; then
    echo "setup: installing headless GL libraries:$missing"
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $missing >/dev/null
  else
    echo "setup: headless rendering needs system libraries; run:"
    echo "  sudo apt-get install -y$missing"
  fi
fi

PYTHON="${PYTHON:-python3}"
"$PYTHON" -c 'import sys; sys.exit(sys.version_info < (3, 11))' || {
  echo "setup: viewbench needs Python >= 3.11 (set PYTHON=...)"; exit 1; }
[ -x .venv/bin/python ] || "$PYTHON" -m venv .venv
# torch first and pinned: a looser request would pull a multi-GB CUDA build.
.venv/bin/pip install -q --disable-pip-version-check torch==2.13.0
.venv/bin/pip install -q --disable-pip-version-check -c constraints.txt -e '.[test,jax,ray]'
# pyrender 0.1.45 pins PyOpenGL 3.1.0, whose OSMesa/EGL support is broken on Python 3.11;
# 3.1.10 works. Installed in its own step so pip does not fall back to an old pyrender.
.venv/bin/pip install -q --disable-pip-version-check --no-deps PyOpenGL==3.1.10
echo "setup: done ($(du -sh .venv | cut -f1) in .venv)"
