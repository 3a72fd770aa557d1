#!/usr/bin/env bash
# Make sure a libLLVM that Dr.Jit can drive is installed (see gridrt/backend.py for which majors work).
# Installs Debian's libllvm19 with apt when none is present and we are root; otherwise explains.
set -euo pipefail
for major in 19 20 21; do
  for dir in /usr/lib/x86_64-linux-gnu /usr/lib/aarch64-linux-gnu /usr/lib64 /usr/lib "/usr/lib/llvm-$major/lib"; do
    if ls "$dir"/libLLVM-"$major".so* "$dir"/libLLVM.so."$major"* >/dev/null 2>&1; then
      echo "libLLVM $major found in $dir"; exit 0
    fi
  done
done
if [ -n "${DRJIT_LIBLLVM_PATH:-}" ] && [ -f "$DRJIT_LIBLLVM_PATH" ]; then
  echo "using DRJIT_LIBLLVM_PATH=$DRJIT_LIBLLVM_PATH"; exit 0
fi
if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
  echo "installing libllvm19 (Dr.Jit refuses LLVM 14 and LLVM 15 and 16 abort on Mitsuba's kernels)"
  apt-get install -y -q libllvm19 >/dev/null 2>&1 || { apt-get update -q >/dev/null && apt-get install -y -q libllvm19 >/dev/null; }
  exit 0
fi
echo "gridrt needs libLLVM 19 or newer for its CPU backend: run 'apt-get install libllvm19' as root," >&2
echo "or install LLVM 19 and set DRJIT_LIBLLVM_PATH to its libLLVM shared library." >&2
exit 1
