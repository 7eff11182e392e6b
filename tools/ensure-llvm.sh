#!/usr/bin/env bash
# Dr.Jit's LLVM backend needs libLLVM >= 16; Debian 12 ships 14/15 by default and
# Dr.Jit aborts the process with them. Install Debian's libllvm19 when no
# libLLVM >= 16 is present (or DRJIT_LIBLLVM_PATH is not set to one).
set -eu
if [ -n "${DRJIT_LIBLLVM_PATH:-}" ] && [ -f "$DRJIT_LIBLLVM_PATH" ]; then
  exit 0
fi
for lib in /usr/lib/*/libLLVM*.so* /usr/lib/libLLVM*.so* /usr/lib/llvm-*/lib/libLLVM*.so*; do
  [ -e "$lib" ] || continue
  major=$(basename "$lib" | sed -E 's/^libLLVM-?([0-9]+).*/\1/')
  case "$major" in ''|*[!0-9]*) continue ;; esac
  if [ "$major" -ge 16 ]; then exit 0; fi
done
echo "ssrtruth setup: no libLLVM >= 16 found; installing Debian's libllvm19" >&2
if ! command -v apt-get >/dev/null 2>&1; then
  echo "ssrtruth setup: apt-get not available; install LLVM >= 16 and set DRJIT_LIBLLVM_PATH" >&2
  exit 1
fi
SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
$SUDO apt-get update -qq
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq libllvm19 >/dev/null
