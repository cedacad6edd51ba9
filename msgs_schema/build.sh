#!/usr/bin/env bash
# Build and install the tribodyn_msgs interface package into a virtual environment.
# Usage: bash msgs_schema/build.sh VENV
# Rebuilt only when a file of the package changes (sha256 stamp in the venv) or the installed
# package does not import. Build tree: build/tribodyn_msgs (relative to the repository root).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(dirname "$here")"
venv="${1:?usage: build.sh VENV}"
venv="$(cd "$venv" && pwd)"
pkg="$here/tribodyn_msgs"
bld="$root/build/tribodyn_msgs"
mkdir -p "$root/build"
stamp="$venv/.tribodyn_msgs.sha256"
py="$venv/bin/python"

hash="$( (cd "$pkg" && find . -type f \( -name '*.msg' -o -name '*.srv' -o -name 'CMakeLists.txt' -o -name 'package.xml' \) \
          -print0 | LC_ALL=C sort -z | xargs -0 sha256sum; echo "$venv") | sha256sum | cut -d' ' -f1)"

# The import check runs the interpreter without DDS: importing message modules starts no node.
if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$hash" ] \
   && "$py" -c 'import tribodyn_msgs.msg' >/dev/null 2>&1; then
  echo "tribodyn_msgs: up to date"
  exit 0
fi

echo "tribodyn_msgs: building into $venv"
t0=$(date +%s)
# A build tree configured for another venv or older sources is discarded.
if [ -f "$bld/CMakeCache.txt" ] && ! grep -q "CMAKE_INSTALL_PREFIX:PATH=$venv\$" "$bld/CMakeCache.txt"; then
  rm -rf "$bld"
fi
export VIRTUAL_ENV="$venv"
export PATH="$venv/bin:$PATH"
export AMENT_PREFIX_PATH="$venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
export CMAKE_PREFIX_PATH="$venv${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}"
cmake -S "$pkg" -B "$bld" -DCMAKE_BUILD_TYPE=Release -DBUILD_TESTING=OFF \
      -DCMAKE_INSTALL_PREFIX="$venv" -DPython3_EXECUTABLE="$py" >"$root/build/tribodyn_msgs.cmake.log" 2>&1 \
  || { tail -40 "$root/build/tribodyn_msgs.cmake.log" >&2; exit 1; }
cmake --build "$bld" -j2 >>"$root/build/tribodyn_msgs.cmake.log" 2>&1 \
  || { tail -40 "$root/build/tribodyn_msgs.cmake.log" >&2; exit 1; }
cmake --install "$bld" >>"$root/build/tribodyn_msgs.cmake.log" 2>&1 \
  || { tail -40 "$root/build/tribodyn_msgs.cmake.log" >&2; exit 1; }
"$py" -c 'import tribodyn_msgs.msg as m; m.EngagementRequest(); m.SensorBlock()' \
  || { echo "tribodyn_msgs: built but does not import" >&2; exit 1; }
echo "$hash" >"$stamp"
echo "tribodyn_msgs: installed in $(( $(date +%s) - t0 )) s (log: build/tribodyn_msgs.cmake.log)"
