#!/usr/bin/env bash
# Install Debian's LLVM 19 shared library (libllvm19) for Mitsuba's LLVM variants (llvm_ad_rgb).
#
# mitsuba 3.9.1 / drjit 1.5.0 JIT-compile with the system libLLVM; LLVM 15 (Debian 12's default) crashes with
# "Cannot select fminimum", LLVM 19 works. cpdgen.backends.mitsuba finds the library by itself
# (DRJIT_LIBLLVM_PATH, else dpkg -L libllvm19, else the usual paths) and falls back to scalar_rgb without it.
#
# Prints the path to put in DRJIT_LIBLLVM_PATH as its last line: `DRJIT_LIBLLVM_PATH=/usr/lib/.../libLLVM.so.19.1`.
# Never fails the caller's setup: without apt-get, root (or sudo), or network it prints why and exits 0.
# Set CPDGEN_SKIP_LLVM=1 to skip.
set -u

note() { echo "install_llvm: $*"; }

find_lib() {
  local p
  if command -v dpkg >/dev/null 2>&1; then
    p=$(dpkg -L libllvm19 2>/dev/null | grep -E '/libLLVM(-19)?\.so\.19(\.1)?$' | head -n 1)
    if [ -n "$p" ] && [ -e "$p" ]; then echo "$p"; return 0; fi
  fi
  for p in /usr/lib/x86_64-linux-gnu/libLLVM.so.19.1 /usr/lib/x86_64-linux-gnu/libLLVM-19.so.1 \
           /usr/lib/aarch64-linux-gnu/libLLVM.so.19.1 /usr/lib/aarch64-linux-gnu/libLLVM-19.so.1 \
           /usr/lib/llvm-19/lib/libLLVM.so.19.1 /usr/lib/llvm-19/lib/libLLVM-19.so; do
    if [ -e "$p" ]; then echo "$p"; return 0; fi
  done
  return 1
}

if [ "${CPDGEN_SKIP_LLVM:-0}" = "1" ]; then
  note "CPDGEN_SKIP_LLVM=1: skipped (Mitsuba will use scalar_rgb)"
  exit 0
fi

if lib=$(find_lib); then
  note "libllvm19 already present"
  echo "DRJIT_LIBLLVM_PATH=$lib"
  exit 0
fi

if ! command -v apt-get >/dev/null 2>&1; then
  note "apt-get is not available: not installing libllvm19 (Mitsuba will use scalar_rgb, 3-6x slower)."
  note "Install LLVM 19 with your package manager and set DRJIT_LIBLLVM_PATH to its libLLVM shared library."
  exit 0
fi

SUDO=""
if [ "$(id -u)" != "0" ]; then
  if command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null; then
    SUDO="sudo -n"
  else
    note "not root and no password-less sudo: not installing libllvm19 (Mitsuba will use scalar_rgb)."
    note "Run: sudo apt-get install -y libllvm19"
    exit 0
  fi
fi

export DEBIAN_FRONTEND=noninteractive
if ! apt-cache show libllvm19 >/dev/null 2>&1; then
  $SUDO apt-get update -qq >/dev/null 2>&1 || note "apt-get update failed (offline?)"
fi
if ! $SUDO apt-get install -y -qq libllvm19 >/dev/null 2>&1; then
  note "apt-get install libllvm19 failed (no such package on this distribution, or offline):"
  note "Mitsuba will use scalar_rgb. Debian 12+ and Ubuntu 24.04+ have libllvm19."
  exit 0
fi

if lib=$(find_lib); then
  note "installed libllvm19"
  echo "DRJIT_LIBLLVM_PATH=$lib"
else
  note "libllvm19 installed but its libLLVM shared library was not found (dpkg -L libllvm19)"
fi
exit 0
