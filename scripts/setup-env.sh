#!/usr/bin/env bash
# Creates .venv with hypersnn-codegen (a regular, non-editable install) and the test tools,
# and installs the C compilers the tests use. Safe to run again.
set -euo pipefail
cd "$(dirname "$0")/.."

# tool -> Debian packages: host compilers, the Cortex-M and AVR cross compilers and the
# emulators the MCU tests use (tests/test_mcu.py), cmake (tests/test_format_cmake.py) and the
# offline Arduino build (tests/test_format_arduino.py: arduino-builder with the AVR core)
declare -A packages=(
  [gcc]="gcc libc6-dev" [g++]="g++" [clang]="clang"
  [arm-none-eabi-gcc]="gcc-arm-none-eabi libnewlib-arm-none-eabi" [qemu-system-arm]="qemu-system-arm"
  [avr-gcc]="gcc-avr avr-libc" [simavr]="simavr" [make]="make" [cmake]="cmake"
  [arduino-builder]="arduino-builder arduino-core-avr"
)
need=()
for tool in gcc g++ clang make cmake arm-none-eabi-gcc qemu-system-arm avr-gcc simavr arduino-builder; do
  command -v "$tool" >/dev/null 2>&1 || need+=(${packages[$tool]})
done
# arduino-builder without the AVR core (installed separately) cannot build for the Uno
[ -d /usr/share/arduino/hardware/arduino/avr ] || need+=(arduino-core-avr)
if [ ${#need[@]} -gt 0 ]; then
  sudo=""; [ "$(id -u)" -eq 0 ] || sudo="sudo"
  echo "installing ${need[*]} (apt)"
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
fi

if [ ! -x .venv/bin/python ]; then
  python3 -m venv .venv
fi
pip_install() {  # this machine's pip config names local mirrors that may be absent: hide that noise
  .venv/bin/python -m pip install -q "$@" 2> >(grep -v "WARNING: Location" >&2)
}
pip_install --upgrade pip
# Every package at the version the tests run with: requirements-lock.txt (pyproject.toml only
# declares ranges). torch first and pinned: the CPU build; an unpinned "torch" would pull a
# multi-GB CUDA build.
pip_install -c requirements-lock.txt "torch==2.13.0"
pip_install -c requirements-lock.txt ".[test]"
