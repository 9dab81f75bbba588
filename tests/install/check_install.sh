#!/usr/bin/env bash
# Installs the built project into a scratch prefix and builds a downstream project against it
# with find_package(qwm). Usage: check_install.sh <build dir> <source dir>
set -euo pipefail
build=$1
source=$2
prefix="$build/install-check/prefix"
work="$build/install-check/downstream"
rm -rf "$build/install-check"
cmake --install "$build" --prefix "$prefix" >/dev/null
cmake -S "$source/tests/install/downstream" -B "$work" -DCMAKE_PREFIX_PATH="$prefix" \
  -DCMAKE_BUILD_TYPE=Release >/dev/null
cmake --build "$work" -j 2 >/dev/null
"$work/downstream"
