#!/usr/bin/env bash
# Build the STM32F405 processor-in-the-loop image for QEMU (boards/stm32f405, features `pil` and
# `qemu`) into its own
# target directory, where `firmware-sim pil --qemu` looks for it.
set -euo pipefail
cd "$(dirname "$0")/../boards/stm32f405"
source ../../scripts/board-config.sh
cargo build --release "${BOARD_CONFIG[@]}" --features pil,qemu --target-dir target/pil
echo "boards/stm32f405/target/pil/thumbv7em-none-eabihf/release/bctt-stm32f405"
