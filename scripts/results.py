#!/usr/bin/env python3
"""The figures of the README and the book, written by the commands that measure them.

    python3 scripts/results.py                    # run every command, write its block
    python3 scripts/results.py --check            # run them, fail where a block is stale
    python3 scripts/results.py --cost FILE        # take scripts/cost.sh's output from FILE
    python3 scripts/results.py --boot FILE        # and scripts/boot-qemu.sh's from FILE

A block is the text between `<!-- results: NAME -->` and `<!-- results: end -->` in README.md,
boards/stm32f405/README.md or a page of docs/book/src. NAME is one of BLOCKS below; each runs its command(s) and writes
the command beside what it printed or measured. Every block is deterministic for its inputs
(flights are seeded, instruction counts are the emulator's), and each runs in seconds but
`cost` and `boot`, which read `scripts/cost.sh` and `scripts/boot-qemu.sh` (about a minute
each; CI hands over the runs it already made).
The scoreboard's table has its own script, `scripts/scoreboard-readme.py` (minutes).

Uses `target/release/firmware-sim` (build it first).
"""
import json
import pathlib
import re
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent
BIN = ROOT / "target" / "release" / "firmware-sim"
BLOCK = re.compile(r"(<!-- results: ([a-z0-9-]+) -->\n)(.*?)(<!-- results: end -->)", re.S)


def sim(*args, ok=(0, 1)):
    r = subprocess.run([str(BIN), *args], cwd=ROOT, capture_output=True, text=True)
    if r.returncode not in ok:
        raise SystemExit(f"firmware-sim {' '.join(args)} exited {r.returncode}:\n{r.stderr}")
    return r.stdout


def printout(args, keep=lambda line: True):
    """`firmware-sim ARGS` and what it prints, as a fenced block."""
    out = "".join(l for l in sim(*args).splitlines(keepends=True) if keep(l))
    return f"`firmware-sim {' '.join(args)}` prints:\n\n```text\n{out}```\n"


def compare():
    return printout(["compare", "--no-disturbances"])


def params():
    return printout(["params"])


def rc():
    args = ["run", "--scenario", "examples/rc-takeoff.toml", "--rc", "examples/rc-arm.csv",
            "--sensors", "mocap"]
    return printout(args, keep=lambda l: l.startswith("arming: ")).replace(
        "prints:", "prints, after its metrics, the machine's events:")


def paper_flights():
    """The 100 s paper flight for each preset, with and without the disturbances."""
    rows = ["| gains | disturbances | outcome | x | y | z | psi |", "|---|---|---|---|---|---|---|"]
    for g in ["paper", "baseline", "tuned", "robust", "robust-id"]:
        for dist in [["--no-disturbances"], []]:
            j = json.loads(sim("run", "--gains", g, *dist, "--json"))
            out = "completed" if j["completed"] else f"lost at {j['diverged_at_s']:.2f} s"
            cells = [f"{j['iae'][a]:.2f} / {j['itae'][a]:.1f}" for a in ["x", "y", "z", "psi"]]
            name = f"`{g}` (default)" if g == "robust-id" else f"`{g}`"
            rows.append(f"| {name} | {'none' if dist else 'all, full size'} | {out} | "
                        + " | ".join(cells) + " |")
    return ("IAE / ITAE per axis (m s / m s^2; psi rad s / rad s^2), from "
            "`firmware-sim run --gains G --json`, with and without `--no-disturbances`:\n\n"
            + "\n".join(rows) + "\n")


COST_ROWS = [
    ("bctt_step_instructions", "BCTTC step, x86 (callgrind)", "instructions"),
    ("px4_step_instructions", "PX4 cascade step, x86 (callgrind)", "instructions"),
    ("estimator_step_instructions", "estimator step, x86 (callgrind)", "instructions"),
    ("bctt_size_bytes", "`size_of::<Bctt>()`", "bytes"),
    ("estimator_size_bytes", "`size_of::<Estimator>()`", "bytes"),
    ("firmware_size_bytes", "the flight loop", "bytes"),
    ("arm_tick_instructions", "STM32F405 tick on sensors (QEMU), mean", "instructions"),
    ("arm_tick_instructions_max", "STM32F405 tick on sensors, longest", "instructions"),
    ("arm_bctt_instructions", "STM32F405 BCTTC step with its identifications", "instructions"),
    ("arm_step_instructions", "STM32F405 BCTTC step alone", "instructions"),
    ("arm_state_tick_instructions", "STM32F405 tick on the true state", "instructions"),
    ("arm_px4_step_instructions", "STM32F405 PX4 step", "instructions"),
    ("arm_flash_bytes", "STM32F405 replay image, flash", "bytes"),
    ("arm_ram_bytes", "STM32F405 replay image, RAM", "bytes"),
]


def cost(text):
    got = {}
    for line in text.splitlines():
        parts = line.split()
        if len(parts) >= 2 and re.fullmatch(r"[a-z0-9_]+", parts[0]) and parts[1].isdigit():
            got[parts[0]] = int(parts[1])
    rows = ["| figure | value | unit |", "|---|---:|---|"]
    for key, what, unit in COST_ROWS:
        if key not in got:
            raise SystemExit(f"scripts/cost.sh printed no `{key}`")
        value = f"{got[key]:,}".replace(",", " ")
        rows.append(f"| {what} (`{key}`) | {value} | {unit} |")
    return "`bash scripts/cost.sh` measures:\n\n" + "\n".join(rows) + "\n"


BOOT_ROWS = [
    ("armed_tick_instructions", "the armed tick: estimator, BCTTC, identifications"),
    ("period_work_instructions", "the rest of the period: links, receiver, pose, checks, arming, STATUSTEXT, telemetry"),
    ("dshot_frame_instructions", "DShot: four frames' BSRR words"),
    ("dshot_capture_instructions", "DShot: four replies read from the 200 samples"),
    ("dshot_decode_instructions", "DShot: four replies decoded to speeds"),
    ("imu_cpu_instructions", "the IMU burst scaled and rotated"),
]
PERIOD_CYCLES = 168_000


def script_output(script, file):
    """What `bash scripts/SCRIPT` printed: read from `file` when given, else run it."""
    if file:
        return pathlib.Path(file).read_text()
    return subprocess.run(["bash", f"scripts/{script}"], cwd=ROOT, capture_output=True,
                          text=True, check=True).stdout


def boot_report(text):
    """What the booted image says of itself, and its sizes."""
    keep = ("gyro:", "motors:", "event:", "loop:", "boot_flash_bytes", "boot_ram_bytes")
    lines = [l for l in text.splitlines() if l.startswith(keep)]
    return "```text\n" + "\n".join(lines) + "\n```\n"


def boot(text):
    got = {}
    for line in text.splitlines():
        m = re.match(r"([a-z_]+) (\d+)(?: \(longest (\d+))?", line)
        if m:
            got[m.group(1)] = (int(m.group(2)), int(m.group(3)) if m.group(3) else None)
    n = lambda v: f"{v:,}".replace(",", " ")
    rows = ["| work | instructions | longest |", "|---|---:|---:|"]
    mean = longest = 0
    for key, what in BOOT_ROWS:
        if key not in got:
            raise SystemExit(f"scripts/boot-qemu.sh printed no `{key}`")
        v, mx = got[key]
        mean += v
        longest += mx if mx is not None else v
        rows.append(f"| {what} (`{key}`) | {n(v)} | {n(mx) if mx is not None else ''} |")
    for key in ["boot_flash_bytes", "boot_ram_bytes", "stack_bytes"]:
        if key not in got:
            raise SystemExit(f"scripts/boot-qemu.sh printed no `{key}`")
    return ("`bash scripts/boot-qemu.sh` measures, over the scripted flight's periods:\n\n"
            + "\n".join(rows) + "\n\n"
            + f"In all {n(mean)} instructions a period at the mean and {n(longest)} at the longest: "
            + f"{100 * mean / PERIOD_CYCLES:.0f} % and {100 * longest / PERIOD_CYCLES:.0f} % of the "
            + f"{n(PERIOD_CYCLES)} cycles of a 1 kHz period at one instruction a cycle. The image "
            + f"flashed is {n(got['boot_flash_bytes'][0])} bytes of flash and {n(got['boot_ram_bytes'][0])} "
            + f"of RAM ({n(got['stack_bytes'][0])} of them the stack's high-water mark).\n")


# Each block from `out(script)`, the output of a measuring script, read once.
BLOCKS = {
    "compare": lambda out: compare(),
    "params": lambda out: params(),
    "rc": lambda out: rc(),
    "paper-flights": lambda out: paper_flights(),
    "cost": lambda out: cost(out("cost.sh")),
    "boot": lambda out: boot(out("boot-qemu.sh")),
    "boot-report": lambda out: boot_report(out("boot-qemu.sh")),
}


def pages():
    yield ROOT / "README.md"
    yield ROOT / "boards" / "stm32f405" / "README.md"
    yield from sorted((ROOT / "docs" / "book" / "src").rglob("*.md"))


def main():
    args = sys.argv[1:]
    check = "--check" in args
    files = {script: args[args.index(flag) + 1] if flag in args else None
             for flag, script in [("--cost", "cost.sh"), ("--boot", "boot-qemu.sh")]}
    outputs = {}

    def out(script):
        if script not in outputs:
            outputs[script] = script_output(script, files[script])
        return outputs[script]

    made, stale, seen = {}, [], 0
    for page in pages():
        text = page.read_text()

        def fill(m):
            nonlocal seen
            name = m.group(2)
            if name not in BLOCKS:
                raise SystemExit(f"{page.relative_to(ROOT)}: unknown results block `{name}`")
            if name not in made:
                made[name] = BLOCKS[name](out)
            seen += 1
            if m.group(3) != made[name]:
                stale.append(f"{page.relative_to(ROOT)}: `{name}`")
            return m.group(1) + made[name] + m.group(4)

        new = BLOCK.sub(fill, text)
        if not check and new != text:
            page.write_text(new)
    if check:
        for s in stale:
            print(f"FAIL: stale results block {s}; run `python3 scripts/results.py`")
        if not stale:
            print(f"{seen} results blocks ({', '.join(sorted(made))}) hold what their commands print")
        return 1 if stale else 0
    print(f"wrote {seen} results blocks ({', '.join(sorted(made))}); {len(stale)} had changed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
