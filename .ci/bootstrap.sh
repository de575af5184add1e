#!/usr/bin/env bash
# Creates .venv with Python >= 3.12 and installs femdem with its pinned stack.
# Called by `make` before every target that needs the venv; it is quick when nothing changed.
set -euo pipefail
cd "$(dirname "$0")/.."

# The oldest suitable Python first: 3.12 is the version the pins and figures were made on.
find_python() {
    local c v
    for c in python3.12 python3.13 python3; do
        if command -v "$c" >/dev/null 2>&1 && "$c" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 12) else 1)' 2>/dev/null; then
            command -v "$c"; return 0
        fi
    done
    if command -v pyenv >/dev/null 2>&1; then
        local root; root=$(pyenv root)
        for v in $(ls -1 "$root/versions" 2>/dev/null | grep -E '^3\.(1[2-9]|[2-9][0-9])\.[0-9]+$' | sort -V); do
            if [ -x "$root/versions/$v/bin/python3" ]; then echo "$root/versions/$v/bin/python3"; return 0; fi
        done
    fi
    return 1
}

# System libraries the gmsh wheel loads at import time.
check_system_libs() {
    local missing=() lib pkg
    for pair in libGLU.so.1:libglu1-mesa libXcursor.so.1:libxcursor1 libXft.so.2:libxft2 libXinerama.so.1:libxinerama1; do
        lib=${pair%%:*}; pkg=${pair##*:}
        ldconfig -p 2>/dev/null | grep -q "$lib" || missing+=("$pkg")
    done
    [ ${#missing[@]} -eq 0 ] && return 0
    if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
        echo "femdem setup: installing system libraries for gmsh: ${missing[*]}"
        apt-get update -q >/dev/null
        DEBIAN_FRONTEND=noninteractive apt-get install -y -q "${missing[@]}" >/dev/null
    else
        echo "femdem setup: gmsh needs system libraries that are missing: ${missing[*]}" >&2
        echo "  install them with:  sudo apt-get install ${missing[*]}" >&2
        exit 1
    fi
}

check_system_libs

stamp=.venv/.femdem-installed
if [ -f "$stamp" ] && [ "$stamp" -nt pyproject.toml ] && [ "$stamp" -nt .ci/bootstrap.sh ] && [ -x .venv/bin/python ]; then
    exit 0
fi

if [ ! -x .venv/bin/python ]; then
    py=$(find_python) || {
        echo "femdem setup: no Python >= 3.12 found (looked on PATH for python3.13, python3.12, python3, then in pyenv)." >&2
        echo "  install one, e.g.  pyenv install 3.12.1   or   apt-get install python3.12 python3.12-venv" >&2
        exit 1
    }
    echo "femdem setup: creating .venv with $py ($("$py" --version))"
    "$py" -m venv .venv
fi
.venv/bin/python -m pip install -q -e ".[test]"
# numpy's AVX-512 loops (power, exp, log, arctan2, ...) round differently from the libm ones it
# uses elsewhere, and a sample is chaotic: the same seed made another rock on an AVX-512 machine.
# Every interpreter of the venv starts with them off (a .pth line runs at start-up, before any
# numpy import), so a seed makes the same rock on every machine; femdem.portable checks it.
site=$(.venv/bin/python -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')
echo 'import os; os.environ.setdefault("NPY_DISABLE_CPU_FEATURES", "X86_V4 AVX512_ICL AVX512_SPR")' > "$site/femdem_portable_numpy.pth"
touch "$stamp"
echo "femdem setup: .venv ready ($(.venv/bin/python --version))"
