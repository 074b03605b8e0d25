#!/usr/bin/env bash
# Replay a recorded SIL flight on an emulated STM32F405 (QEMU netduinoplus2) and compare every
# output with the host, bit for bit. Prints one `name value` a line (`docs/INTERFACES.md` style):
#   arm_replay_ticks, host_hash, arm_hash          the stream and both output hashes
#   arm_tick_instructions, arm_bctt_instructions   Thumb-2 instructions per tick (QEMU icount,
#                                                  SysTick calibrated on a loop of known length)
#   arm_step_instructions                          the controller step alone, without the
#                                                  identifications after it
#   arm_tick_instructions_max                      the longest tick of the replay, likewise
#   arm_stack_bytes                                stack high-water mark of the replay image
#   arm_flash_bytes, arm_ram_bytes                 of the image that is flashed: vector table,
#                                                  code, constants and data; statics plus the
#                                                  replay image's stack high-water mark
# With a second argument `px4`, the replay runs PX4's cascade (the tuned set) on the same
# records, and the image is built with the board's `px4` feature. With `sensors`, the recording
# is a mocap flight's sensor samples (`bctt-replay record-sensors`) and the image (feature
# `sensors`) runs the estimator and the BCTTC on them: the tick a flight on sensors runs.
# Exits 1 when the hashes differ. Needs the thumbv7em-none-eabihf target and qemu-system-arm.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/board-config.sh
ticks=${1:-10000}
controller=${2:-bctt}
record=record
case $controller in
    bctt) features=qemu; hash_arg= ;;
    px4) features=qemu,px4; hash_arg=px4 ;;
    sensors) features=qemu,sensors; hash_arg=sensors; record=record-sensors ;;
    *) echo "arm-replay.sh: controller bctt, px4 or sensors, not $controller" >&2; exit 2 ;;
esac
board=boards/stm32f405
elf=$board/target/thumbv7em-none-eabihf/release/bctt-stm32f405

cargo build --release -q -p firmware-sim --bin bctt-replay
(cd $board && cargo build --release -q "${BOARD_CONFIG[@]}")
read -r flash_vt flash_text flash_ro flash_data static_bss < <(size -A "$elf" | awk '
  $1 == ".vector_table" { vt = $2 } $1 == ".text" { t = $2 } $1 == ".rodata" { r = $2 }
  $1 == ".data" { d = $2 } $1 == ".bss" || $1 == ".uninit" { b += $2 }
  END { print vt + 0, t + 0, r + 0, d + 0, b + 0 }')
(cd $board && cargo build --release -q "${BOARD_CONFIG[@]}" --features "$features")

work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
target/release/bctt-replay $record "$work/replay.bin" "$ticks" > "$work/record.txt"
grep -q "^sil_match $ticks$" "$work/record.txt"
target/release/bctt-replay hash "$work/replay.bin" $hash_arg > "$work/host.txt"
(cd "$work" && timeout 900 qemu-system-arm -machine netduinoplus2 -nographic -monitor none \
    -serial none -semihosting-config enable=on,target=native -icount shift=0 \
    -kernel "$OLDPWD/$elf") > "$work/arm.txt"
get() { awk -v k="$1" '$1 == k { print $2 }' "$2"; }
host_hash=$(get hash "$work/host.txt")
arm_hash=$(get hash "$work/arm.txt")
stack=$(get stack_bytes "$work/arm.txt")
echo "arm_replay_ticks $(get ticks "$work/arm.txt")"
echo "host_hash $host_hash"
echo "arm_hash $arm_hash"
echo "arm_systick_per_kinsn $(get systick_per_kinsn "$work/arm.txt")"
echo "arm_tick_instructions $(get tick_instructions "$work/arm.txt")"
echo "arm_bctt_instructions $(get bctt_instructions "$work/arm.txt")"
echo "arm_step_instructions $(get step_instructions "$work/arm.txt")"
echo "arm_tick_instructions_max $(get tick_instructions_max "$work/arm.txt")"
echo "arm_stack_bytes $stack"
echo "arm_flash_bytes $((flash_vt + flash_text + flash_ro + flash_data))"
echo "arm_ram_bytes $((flash_data + static_bss + stack))"
if [ "$(get ticks "$work/arm.txt")" != "$ticks" ] || [ -z "$host_hash" ] || [ "$host_hash" != "$arm_hash" ]; then
    echo "FAIL: the emulated MCU's outputs differ from the host's" >&2
    exit 1
fi
