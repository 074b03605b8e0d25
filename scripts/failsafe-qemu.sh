#!/usr/bin/env bash
# The fail-safe on the emulated STM32F405 (QEMU netduinoplus2): the replay image built to panic
# (`panic-test`), then to take a hard fault (`hardfault-test`), at tick 2000 of a recorded SIL
# flight. Each must print the ESC duties it was flying (at least one above zero) and the duties
# read back after the stop (all zero). Prints one `name value...` a line; exits 1 on a failure.
# Needs the thumbv7em-none-eabihf target and qemu-system-arm.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/board-config.sh
board=boards/stm32f405
elf=$board/target/thumbv7em-none-eabihf/release/bctt-stm32f405
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

cargo build --release -q -p firmware-sim --bin bctt-replay
target/release/bctt-replay record "$work/replay.bin" 3000 > /dev/null
bad=0
for feature in panic-test hardfault-test; do
    (cd $board && cargo build --release -q "${BOARD_CONFIG[@]}" --features "$feature")
    rc=0
    (cd "$work" && timeout 300 qemu-system-arm -machine netduinoplus2 -nographic -monitor none \
        -serial none -semihosting-config enable=on,target=native -icount shift=0 \
        -kernel "$OLDPWD/$elf") > "$work/$feature.txt" || rc=$?
    sed "s/^/$feature: /" "$work/$feature.txt" | grep -E 'escs_|failure'
    at=$(awk '$1 == "escs_at_failure" { print $2 + $3 + $4 + $5 }' "$work/$feature.txt")
    after=$(awk '$1 == "escs_after_stop" { print $2 "," $3 "," $4 "," $5 }' "$work/$feature.txt")
    if [ "$rc" -ne 1 ]; then echo "FAIL: $feature: QEMU exited $rc, not the failure exit 1"; bad=1; fi
    if [ -z "$at" ] || [ "$at" -eq 0 ]; then echo "FAIL: $feature: no duties flying when it failed"; bad=1; fi
    if [ "$after" != "0,0,0,0" ]; then echo "FAIL: $feature: ESC channels after the stop: '$after'"; bad=1; fi
done
[ "$bad" -eq 0 ] && echo "failsafe: every ESC channel read back at zero after a panic and after a hard fault"
exit "$bad"
