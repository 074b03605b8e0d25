# Sourced by the scripts that build the STM32F405 image. BOARD_CONFIG holds cargo's flags for a
# build whose bytes do not depend on where the checkout or cargo's registry lies: the panic
# locations of the path and registry dependencies (in .rodata) name `/bctt/...` and `/cargo/...`
# instead of their absolute paths, so that the flash a script measures is the same on every
# machine. The flags join the board's own (`boards/stm32f405/.cargo/config.toml`).
bctt_root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
bctt_cargo_home=$(cd "${CARGO_HOME:-$HOME/.cargo}" && pwd)
BOARD_CONFIG=(--config "target.thumbv7em-none-eabihf.rustflags=[\"--remap-path-prefix=$bctt_root=/bctt\",\"--remap-path-prefix=$bctt_cargo_home=/cargo\"]")
