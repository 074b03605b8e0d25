#!/usr/bin/env python3
"""The README's results table is the scoreboard's (`firmware-sim scoreboard --markdown`), and
docs/PX4_TUNING.md's printout is what `firmware-sim px4-tune` prints.

    python3 scripts/scoreboard-readme.py          # fly the board, write both into the docs
    python3 scripts/scoreboard-readme.py --check  # fly it, fail unless the docs hold both

The table sits between `<!-- scoreboard:begin -->` and `<!-- scoreboard:end -->`. Every row is
deterministic for the seed but the wall time's, which `--check` leaves out of the comparison.
Uses `target/release/firmware-sim` (build it first).
"""
import pathlib
import subprocess
import sys
import tempfile

ROOT = pathlib.Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
BEGIN, END = "<!-- scoreboard:begin -->", "<!-- scoreboard:end -->"
BIN = ROOT / "target" / "release" / "firmware-sim"


def fly():
    with tempfile.TemporaryDirectory() as d:
        out = pathlib.Path(d) / "board.md"
        subprocess.run([str(BIN), "scoreboard", "--markdown", str(out)], check=True, cwd=ROOT,
                       stdout=subprocess.DEVNULL)
        return out.read_text()


def split(text):
    a, b = text.index(BEGIN), text.index(END)
    return text[: a + len(BEGIN)], text[a + len(BEGIN): b], text[b:]


def deterministic(table):
    return [l for l in table.strip().splitlines() if "not deterministic" not in l]


TUNING = ROOT / "docs" / "PX4_TUNING.md"
TUNE_HEAD = "`firmware-sim px4-tune` prints:\n\n```\n"


def tuning(check):
    """The px4-tune block of docs/PX4_TUNING.md against the command's output; 0 if they agree."""
    out = subprocess.run([str(BIN), "px4-tune"], check=True, cwd=ROOT, capture_output=True,
                         text=True).stdout
    text = TUNING.read_text()
    a = text.index(TUNE_HEAD) + len(TUNE_HEAD)
    b = text.index("```", a)
    if check:
        if text[a:b] != out:
            print("docs/PX4_TUNING.md's printout differs from `firmware-sim px4-tune`:")
            print(out)
            return 1
        print("docs/PX4_TUNING.md holds what `firmware-sim px4-tune` prints")
        return 0
    TUNING.write_text(text[:a] + out + text[b:])
    return 0


def main():
    check = "--check" in sys.argv[1:]
    if tuning(check):
        return 1
    head, old, tail = split(README.read_text())
    new = fly()
    if check:
        if deterministic(old) != deterministic(new):
            print("README.md's scoreboard differs from `firmware-sim scoreboard --markdown`:")
            for a, b in zip(deterministic(old) + [""] * 99, deterministic(new)):
                if a != b:
                    print(f"  README: {a}\n  board:  {b}")
            print("run `python3 scripts/scoreboard-readme.py` to write the board's table")
            return 1
        print(f"README.md holds the scoreboard's table ({len(deterministic(new)) - 2} deterministic rows)")
        return 0
    README.write_text(head + "\n" + new + tail)
    print("wrote the scoreboard's table into README.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
