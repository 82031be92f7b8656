#!/usr/bin/env bash
# Set up sparsemocap from this source tree on a fresh machine:
#   1. the system dependencies of the C++ build: the header-only library
#      nanoflann and a C++ compiler (and the Python headers). On Debian/Ubuntu
#      they are installed with apt-get when root or sudo is at hand; otherwise
#      the script prints the exact command and stops.
#   2. `pip install .` (extra pip arguments are passed on, e.g.
#      `bash scripts/setup.sh -e` or `bash scripts/setup.sh --quiet`).
# Run it inside a virtual environment (python3 -m venv .venv && . .venv/bin/activate)
# or a conda environment; PYTHON=... picks another interpreter.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
say() { printf 'setup: %s\n' "$*" >&2; }

command -v "$PY" >/dev/null || { say "no $PY on PATH: install Python 3.9 or newer"; exit 1; }

# A Python that pip may install into: an externally managed system Python
# (PEP 668, Debian's /usr/bin/python3) refuses `pip install` outside a venv.
if "$PY" - <<'EOF'
import os, sys, sysconfig
in_env = sys.prefix != sys.base_prefix or "CONDA_PREFIX" in os.environ
managed = os.path.exists(os.path.join(sysconfig.get_path("stdlib"), "EXTERNALLY-MANAGED"))
sys.exit(0 if managed and not in_env else 1)
EOF
then
  say "$PY is the system's externally managed Python; make a virtual environment first:"
  say "    python3 -m venv .venv && . .venv/bin/activate && bash scripts/setup.sh"
  exit 1
fi
"$PY" -m pip --version >/dev/null 2>&1 || {
  say "$PY has no pip: on Debian/Ubuntu install python3-venv (or python3-pip) and make a virtual environment"
  exit 1
}

# nanoflann where CMake's find_package(nanoflann CONFIG) looks for it (the
# build itself decides; this only spares a failed build).
have_nanoflann() {
  local prefix
  for prefix in ${CMAKE_PREFIX_PATH:+${CMAKE_PREFIX_PATH//:/ }} ${nanoflann_ROOT:-} ${CONDA_PREFIX:-} ${HOMEBREW_PREFIX:-} \
                /usr /usr/local /opt/homebrew; do
    [ -f "$prefix/include/nanoflann.hpp" ] && return 0
  done
  return 1
}
have_compiler() { command -v c++ >/dev/null || command -v g++ >/dev/null || command -v clang++ >/dev/null; }
have_python_headers() {
  "$PY" -c 'import os, sys, sysconfig; sys.exit(not os.path.exists(os.path.join(sysconfig.get_paths()["include"], "Python.h")))'
}

missing=()
have_nanoflann || missing+=(libnanoflann-dev)
have_compiler || missing+=(g++)
have_python_headers || missing+=(python3-dev)

if [ ${#missing[@]} -gt 0 ] && [ "${missing[*]}" = libnanoflann-dev ] \
   && [ "${SPARSEMOCAP_ALLOW_DOWNLOADS:-}" = ON ]; then
  say "nanoflann not installed; SPARSEMOCAP_ALLOW_DOWNLOADS=ON, so the build downloads it"
  missing=()
fi

if [ ${#missing[@]} -gt 0 ]; then
  if command -v apt-get >/dev/null; then
    SUDO=()
    if [ "$(id -u)" -ne 0 ]; then
      if command -v sudo >/dev/null; then
        SUDO=(sudo)
      else
        say "missing ${missing[*]}; as root run:"
        say "    apt-get update && apt-get install -y ${missing[*]}"
        exit 1
      fi
    fi
    say "installing ${missing[*]} with apt-get"
    "${SUDO[@]}" apt-get update -qq
    DEBIAN_FRONTEND=noninteractive "${SUDO[@]}" apt-get install -y -qq --no-install-recommends "${missing[@]}"
  else
    say "missing: ${missing[*]} (nanoflann headers / a C++ compiler / Python headers). Install nanoflann with"
    say "    Homebrew:     brew install nanoflann"
    say "    conda-forge:  conda install -c conda-forge nanoflann cxx-compiler"
    say "or let the build download it: SPARSEMOCAP_ALLOW_DOWNLOADS=ON bash scripts/setup.sh"
    exit 1
  fi
fi

say "$PY -m pip install ${*:+$* }."
"$PY" -m pip install "$@" .

command -v sparsemocap >/dev/null || {
  say "installed, but the sparsemocap command is not on PATH: add $("$PY" -c 'import sysconfig; print(sysconfig.get_path("scripts"))') to PATH"
  exit 1
}
say "done: $(sparsemocap --version)"
