#!/usr/bin/env bash
# Deterministic cost figures: instructions per step counted by callgrind (repeatable for the
# same binary and inputs whatever else the machine does), struct sizes, and the footprint of
# the no_std proof binary. Output: one `name number` a line (`docs/INTERFACES.md`).
set -euo pipefail
cd "$(dirname "$0")/.."

command -v valgrind >/dev/null || { echo "cost.sh: valgrind is required" >&2; exit 2; }
cargo build --release -q -p firmware-sim --bin bctt-cost --bin bctt-sizes
cargo build --release -q --manifest-path nostd-proof/Cargo.toml

bin=target/release/bctt-cost
steps=10000
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT

per_step() {
    local what=$1 fn=$2
    valgrind --tool=callgrind --callgrind-out-file="$out/$what.cg" \
        --toggle-collect="*$fn*" "$bin" "$what" >/dev/null 2>"$out/$what.log"
    local total
    total=$(grep -E '^(summary|totals):' "$out/$what.cg" | head -1 | awk '{print $2}')
    echo $(( (total + steps / 2) / steps ))
}

echo "bctt_step_instructions $(per_step bctt measure_bctt)"
echo "pd_step_instructions $(per_step pd measure_pd)"
echo "px4_step_instructions $(per_step px4 measure_px4)"
echo "plant_substep_instructions $(per_step plant measure_plant)"
echo "estimator_step_instructions $(per_step estimator measure_estimator)"
echo "estimator_identify_step_instructions $(per_step estimator-identify measure_estimator)"
echo "estimator_identify_drag_step_instructions $(per_step estimator-identify-drag measure_estimator)"
target/release/bctt-sizes
read -r text data bss _ < <(size nostd-proof/target/release/bctt-nostd-proof | tail -1)
echo "nostd_text_bytes $text"
echo "nostd_bss_bytes $bss"
# On the MCU: the replay of a recorded SIL flight on the emulated STM32F405 (scripts/arm-replay.sh),
# bit-identical to the host or nothing is printed and the script fails. The tick a flight runs:
# a mocap flight's sensor samples through the estimator and the BCTTC.
bash scripts/arm-replay.sh 10000 sensors | grep -E '^arm_(tick|bctt|step)_instructions(_max)? |^arm_(flash|ram|stack)_bytes |_hash '
# The same loop fed the true state (the paper's assumption): no estimator in the tick.
bash scripts/arm-replay.sh | awk '
  $1 == "arm_tick_instructions" { print "arm_state_tick_instructions", $2 }
  $1 == "arm_bctt_instructions" { print "arm_state_bctt_instructions", $2 }
  $1 == "arm_step_instructions" { print "arm_state_step_instructions", $2 }
  $1 == "arm_tick_instructions_max" { print "arm_state_tick_instructions_max", $2 }
  $1 == "arm_hash" { print "arm_state_hash", $2 }'
# PX4's cascade on the same records, its hash checked against the host's likewise.
bash scripts/arm-replay.sh 10000 px4 | awk '
  $1 == "arm_tick_instructions" { print "arm_px4_tick_instructions", $2 }
  $1 == "arm_bctt_instructions" { print "arm_px4_step_instructions", $2 }
  $1 == "arm_hash" { print "arm_px4_hash", $2 }'
