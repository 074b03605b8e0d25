#!/usr/bin/env bash
# The flashed image booted on the emulated STM32F405 (QEMU netduinoplus2), built with
# `qemu-boot` (the internal oscillator, since QEMU models no PLL, and reports over semihosting).
# Nothing answers on SPI1 there: the image must report the missing gyro by name and hold zero
# throttle (DShot stop frames on M1-M4) for its 1 s; then it flies its loop on a gyro in memory
# with scripted links (`report::Script`): arming refused with no receiver, armed once the
# receiver and the pose come and the arm switch goes on, cut by the kill switch; and reports the
# loop's state and its stack's high-water mark. Prints the image's
# report, then `boot_flash_bytes` and `boot_ram_bytes` (statics and that high-water mark) of the
# image that is flashed, and exits 1 when a check fails.
# Needs the thumbv7em-none-eabihf target and qemu-system-arm.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/board-config.sh
board=boards/stm32f405
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

(cd $board && cargo build --release -q "${BOARD_CONFIG[@]}" && cargo build --release -q "${BOARD_CONFIG[@]}" --features qemu-boot --target-dir target/boot)
read -r flash data bss < <(size -A $board/target/thumbv7em-none-eabihf/release/bctt-stm32f405 | awk '
  $1 == ".vector_table" || $1 == ".text" || $1 == ".rodata" { f += $2 } $1 == ".data" { d = $2 }
  $1 == ".bss" || $1 == ".uninit" { b += $2 } END { print f + d, d + 0, b + 0 }')
rc=0
timeout 600 qemu-system-arm -machine netduinoplus2 -nographic -monitor none -serial none \
    -semihosting-config enable=on,target=native -icount shift=0 \
    -kernel $board/target/boot/thumbv7em-none-eabihf/release/bctt-stm32f405 > "$work/boot.txt" || rc=$?
cat "$work/boot.txt"
stack=$(awk '$1 == "stack_bytes" { print $2 }' "$work/boot.txt")
echo "boot_flash_bytes $flash"
echo "boot_ram_bytes $((data + bss + ${stack:-0}))"
bad=0
[ "$rc" -eq 0 ] || { echo "FAIL: QEMU exited $rc"; bad=1; }
grep -q '^gyro: none on SPI1: WHO_AM_I (0x75) answered 0x00' "$work/boot.txt" \
    || { echo "FAIL: the missing gyro is not reported by name"; bad=1; }
grep -q '^motors: 1000 periods held at zero throttle: frames 0x000f 0x000f 0x000f 0x000f, throttle 0 0 0 0 on M1-M4$' "$work/boot.txt" \
    || { echo "FAIL: the image did not hold zero throttle"; bad=1; }
for line in 'event: arming refused: receiver not linked' 'event: armed' 'event: killed: motors cut' 'loop: Cut, 2500 ticks'; do
    grep -q "^$line" "$work/boot.txt" || { echo "FAIL: no '$line' from the scripted flight"; bad=1; }
done
[ -n "$stack" ] || { echo "FAIL: no stack high-water mark"; bad=1; }
[ "$flash" -le 131072 ] || { echo "FAIL: flash $flash > 128 KiB"; bad=1; }
[ $((data + bss + ${stack:-0})) -le 32768 ] || { echo "FAIL: RAM > 32 KiB"; bad=1; }
[ "$bad" -eq 0 ] && echo "boot: the missing gyro reported by name, zero throttle held; arming refused without a receiver, armed, cut by the kill switch; flash and RAM within 128 and 32 KiB"
exit "$bad"
