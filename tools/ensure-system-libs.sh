#!/usr/bin/env bash
# System libraries that pip cannot install:
# - Dr.Jit's LLVM backend needs libLLVM >= 16; Debian 12 ships 14/15 by default and
#   Dr.Jit aborts the process with them. Install Debian's libllvm19 when no
#   libLLVM >= 16 is present (or DRJIT_LIBLLVM_PATH is not set to one).
# - The moderngl pipeline needs EGL and Mesa's llvmpipe driver for a headless GL
#   context on machines without a GPU (libegl1, libegl-mesa0, libgl1-mesa-dri).
# - The report's browser test needs Debian's chromium and chromium-driver.
set -eu
packages=""

need_llvm=1
if [ -n "${DRJIT_LIBLLVM_PATH:-}" ] && [ -f "$DRJIT_LIBLLVM_PATH" ]; then
  need_llvm=0
fi
for lib in /usr/lib/*/libLLVM*.so* /usr/lib/libLLVM*.so* /usr/lib/llvm-*/lib/libLLVM*.so*; do
  [ "$need_llvm" -eq 1 ] || break
  [ -e "$lib" ] || continue
  major=$(basename "$lib" | sed -E 's/^libLLVM-?([0-9]+).*/\1/')
  case "$major" in ''|*[!0-9]*) continue ;; esac
  if [ "$major" -ge 16 ]; then need_llvm=0; fi
done
[ "$need_llvm" -eq 0 ] || packages="$packages libllvm19"

have_lib() {
  for f in /usr/lib/*/"$1" /usr/lib/"$1"; do [ -e "$f" ] && return 0; done
  return 1
}
have_lib libEGL.so.1 || packages="$packages libegl1"
have_lib libEGL_mesa.so.0 || packages="$packages libegl-mesa0"
have_lib dri/swrast_dri.so || packages="$packages libgl1-mesa-dri"
have_lib libOpenGL.so.0 || packages="$packages libopengl0"
# The HTML report is tested in a real browser: Debian's Chromium, headless.
[ -x /usr/bin/chromium ] || packages="$packages chromium"
# Selenium drives it through Debian's ChromeDriver (no download at test time).
[ -x /usr/bin/chromedriver ] || packages="$packages chromium-driver"

[ -n "$packages" ] || exit 0
echo "ssrtruth setup: installing Debian packages:$packages" >&2
if ! command -v apt-get >/dev/null 2>&1; then
  echo "ssrtruth setup: apt-get not available; install$packages by hand (or LLVM >= 16 and set DRJIT_LIBLLVM_PATH)" >&2
  exit 1
fi
SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
$SUDO apt-get update -qq
# shellcheck disable=SC2086
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq $packages >/dev/null
