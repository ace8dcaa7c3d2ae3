# Sourced by quickstart.sh and test.sh: picks the Python to install hmpnm into
# and sets $PY to it.
#   - inside an active virtual environment: that environment's python;
#   - else the machine's python3 (or $PYTHON), if pip may install into it;
#   - else (Debian's own python3 refuses system-wide pip installs, PEP 668):
#     a virtual environment in ./.venv, made once and reused.
set -eu

BASE_PY=${PYTHON:-python3}

as_root() {
    if [ "$(id -u)" = 0 ]; then "$@"; else sudo "$@"; fi
}

apt_install() {
    # apt_install PKG...: install the Debian packages that are missing.
    missing=""
    for pkg in "$@"; do
        dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" \
            || missing="$missing $pkg"
    done
    if [ -n "$missing" ]; then
        echo "hmpnm setup: apt-get install -y$missing" >&2
        as_root env DEBIAN_FRONTEND=noninteractive apt-get update -q
        # shellcheck disable=SC2086
        as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -q $missing
    fi
}

in_venv() {
    "$1" -c 'import sys; sys.exit(0 if sys.prefix != sys.base_prefix else 1)' 2>/dev/null
}

externally_managed() {
    "$1" -c 'import sys, sysconfig, os
sys.exit(0 if os.path.exists(os.path.join(sysconfig.get_path("stdlib"), "EXTERNALLY-MANAGED")) else 1)'
}

if ! command -v "$BASE_PY" >/dev/null 2>&1; then
    apt_install python3
fi

if [ -n "${VIRTUAL_ENV:-}" ] && [ -x "$VIRTUAL_ENV/bin/python" ]; then
    PY="$VIRTUAL_ENV/bin/python"
elif in_venv "$BASE_PY"; then
    PY="$BASE_PY"
elif externally_managed "$BASE_PY"; then
    if [ ! -x .venv/bin/python ]; then
        if ! "$BASE_PY" -m venv .venv >/dev/null 2>&1; then
            rm -rf .venv
            ver=$("$BASE_PY" -c 'import sys; print(f"{sys.version_info[0]}.{sys.version_info[1]}")')
            apt_install "python$ver-venv"
            "$BASE_PY" -m venv .venv
        fi
    fi
    PY="$(pwd)/.venv/bin/python"
    echo "hmpnm setup: $BASE_PY is externally managed; using the virtual environment ./.venv" >&2
else
    PY="$BASE_PY"
fi

if ! "$PY" -m pip --version >/dev/null 2>&1; then
    "$PY" -m ensurepip --upgrade >/dev/null 2>&1 || apt_install python3-pip
fi
export PIP_DISABLE_PIP_VERSION_CHECK=1
export PIP_ROOT_USER_ACTION=ignore
