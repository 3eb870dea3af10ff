#!/usr/bin/env bash
# Installs what a make target needs, so that a fresh machine needs nothing done by hand.
#   tools/ensure-deps.sh apt GROUP...   Debian packages of the named groups
#   tools/ensure-deps.sh venv           the project venv (.venv) from hil/requirements.txt
# As root, missing Debian packages are installed with apt-get; otherwise the exact command is
# printed and the script fails, since the build cannot go on without them.
set -euo pipefail
top=$(cd "$(dirname "$0")/.." && pwd)

declare -A groups=(
  [host]="g++ make pkg-config libeigen3-dev nlohmann-json3-dev libcmocka-dev"
  [firmware]="gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm python3"
  [bench]="valgrind"
  [hil]="user-mode-linux iproute2 kmod can-utils"
  [fuzz]="clang libclang-rt-14-dev"
  [linuxcnc]="linuxcnc-uspace linuxcnc-uspace-dev"
)

apt_group() {
  local missing=() pkg
  for g in "$@"; do
    [[ -n "${groups[$g]:-}" ]] || { echo "ensure-deps: unknown group '$g'" >&2; exit 2; }
    for pkg in ${groups[$g]}; do
      dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q 'install ok installed' || missing+=("$pkg")
    done
  done
  [[ ${#missing[@]} -eq 0 ]] && return 0
  local cmd="apt-get install -y --no-install-recommends ${missing[*]}"
  if [[ $(id -u) -eq 0 ]]; then
    echo "ensure-deps: installing ${missing[*]}"
    # A fresh machine has no package lists; update once, quietly, then install.
    DEBIAN_FRONTEND=noninteractive apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $cmd -qq >/dev/null
  else
    echo "ensure-deps: missing Debian packages; run:" >&2
    echo "  sudo apt-get update && sudo $cmd" >&2
    exit 1
  fi
}

venv() {
  local req="$top/hil/requirements.txt" stamp="$top/.venv/.stamp"
  if [[ ! -x "$top/.venv/bin/python" ]]; then
    python3 -m venv "$top/.venv"
  fi
  if [[ ! -f "$stamp" || "$req" -nt "$stamp" || "$top/hil/pyproject.toml" -nt "$stamp" ]]; then
    "$top/.venv/bin/python" -m pip install -q --disable-pip-version-check -r "$req"
    "$top/.venv/bin/python" -m pip install -q --disable-pip-version-check --no-deps --no-build-isolation -e "$top/hil"
    touch "$stamp"
  fi
}

case "${1:-}" in
  apt) shift; apt_group "$@" ;;
  venv) venv ;;
  *) echo "usage: $0 apt GROUP... | venv" >&2; exit 2 ;;
esac
