#!/usr/bin/env python3
"""Sensitivity of the default design (issue "Robust flight", acceptance "Sensitivity").

Draws N seeded perturbations of `DesignSpec::robust_id`, the default: every scalar design ratio
of `robust` (the 18 of the `[design]` table), `robust-id`'s yaw-rate bound, the attitude observer's
bandwidth and the yaw supervisor's `drift_lost`, each scaled by its own factor uniform in
[1 - S, 1 + S] (Python's `random`, seeded), and the time constants of its two identifications
and its yaw desaturation's share, drawn from a stream of their own (so that draw i scales the
ratios as `--design robust`'s draw i does). For each draw it writes a gains file, flies the
paper flight with every disturbance (`run --json`) and the survival matrix
(`matrix --runs R --seed 1 --json`, ideal sensors), and prints one line per draw as it goes,
then the summary. The bound asked for: each draw completes the paper flight and >= 90 % of
the matrix.

    python3 scripts/sensitivity.py [--draws 20] [--spread 0.1] [--seed 1] [--runs 20] [--out DIR]
                                   [--design robust-id|robust|fast-position|yaw-desaturation]

`--design robust` perturbs the `robust` preset: the same ratios, without the three options.
`--design fast-position` perturbs `examples/fast-position.toml` instead: its velocity-filter,
velocity and vertical ratios, and its yaw hold and reacquire rate beside `drift_lost`.
`--design yaw-desaturation` perturbs `examples/yaw-desaturation.toml`: the draws of
`--design robust-id` with `robust`'s yaw-rate bound (0.5 rad/s) in place of `robust-id`'s.

Needs the release build: `cargo build --release -p firmware-sim`.
"""
import argparse
import json
import pathlib
import random
import subprocess
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parent.parent
BIN = ROOT / "target" / "release" / "firmware-sim"

# DesignSpec::robust (crates/bctt-core/src/design.rs): the scalar ratios of `[design]`.
ROBUST = {
    "thrust_reserve": 0.7780593,
    "vertical_priority": 1.404645,
    "motor_headroom": 0.4693182,
    "propeller_ratio": 10.0,
    "rate_error": [2.75, 1.0],
    "angle_ratio": [1.206803, 2.420965],
    "angle_integral": 0.125059,
    "attitude_filter_ratio": 1.784297,
    "position_ratio": 4.211041,
    "velocity_ratio": 0.7984144,
    "velocity_filter_ratio": 1.27252,
    "position_integral": [0.01835647, 0.01743967],
    "position_adaptation": 0.04791168,
    "inner_integral": [0.3535823, 1.5],
}
MAX_YAW_RATE = 0.5
ATTITUDE_OBSERVER = 1.0  # ROBUST_ATTITUDE_OBSERVER, 1/s
DRIFT_LOST = 0.05  # ROBUST_DRIFT_LOST, rad/s

# examples/fast-position.toml over robust: the ratios it sets (vertical_ratio drawn after
# velocity_filter_ratio), and its yaw supervisor's hold (s) and reacquire rate (rad/s).
FAST_POSITION = {"velocity_ratio": 1.0, "velocity_filter_ratio": 2.0, "vertical_ratio": 1.5}
FAST_YAW = {"thrust_hold_s": 0.5, "reacquire_rate": 0.2}

# DesignSpec::robust_id over robust: its yaw-rate bound, and its options beyond robust's.
ROBUST_ID_MAX_YAW_RATE = 0.25
DESATURATION = {"back_emf_identification": 1.0, "drag_identification": 1.0, "yaw_desaturation": 0.5}


def design(name):
    """The design ratios, the yaw supervisor's extra fields, the extra options and the
    yaw-rate bound of `name`, in drawing order."""
    if name == "robust":
        return ROBUST, {}, {}, MAX_YAW_RATE
    if name == "robust-id":
        return ROBUST, {}, DESATURATION, ROBUST_ID_MAX_YAW_RATE
    if name == "yaw-desaturation":
        return ROBUST, {}, DESATURATION, MAX_YAW_RATE
    ratios = {}
    for key, value in ROBUST.items():
        ratios[key] = FAST_POSITION.get(key, value)
        if key == "velocity_filter_ratio":
            ratios["vertical_ratio"] = FAST_POSITION["vertical_ratio"]
    return ratios, FAST_YAW, {}, MAX_YAW_RATE


def draw_file(rng, spread, ratios, yaw, extra, extra_rng, max_yaw_rate):
    """A gains file of one draw of the design `ratios` (and the yaw fields `yaw`), and the
    factors drawn; the options `extra` are drawn from their own stream `extra_rng`, so that
    `rng` draws what it draws without them."""
    factors = []

    def scale(v):
        f = rng.uniform(1.0 - spread, 1.0 + spread)
        factors.append(f)
        return v * f

    lines = ['base = "robust"', "[design]"]
    for key, value in ratios.items():
        if isinstance(value, list):
            lines.append(f"{key} = [{', '.join(repr(scale(v)) for v in value)}]")
        else:
            lines.append(f"{key} = {scale(value)!r}")
    lines += [
        "[options]",
        f"max_yaw_rate = {scale(max_yaw_rate)!r}",
        f"attitude_observer = {scale(ATTITUDE_OBSERVER)!r}",
        "yaw_yield = { "
        + ", ".join(
            [f"drift_lost = {scale(DRIFT_LOST)!r}"] + [f"{k} = {scale(v)!r}" for k, v in yaw.items()]
        )
        + " }",
    ]
    for key, value in extra.items():
        f = extra_rng.uniform(1.0 - spread, 1.0 + spread)
        factors.append(f)
        lines.append(f"{key} = {value * f!r}")
    return "\n".join(lines) + "\n", factors


def fly(args):
    out = subprocess.run([str(BIN), *args], capture_output=True, text=True)
    if out.returncode == 2:
        sys.exit(f"firmware-sim {' '.join(args)}: {out.stderr}")
    return json.loads(out.stdout)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--draws", type=int, default=20)
    p.add_argument("--spread", type=float, default=0.1)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--runs", type=int, default=20)
    p.add_argument("--out", default="target/sensitivity")
    p.add_argument(
        "--design",
        choices=["robust-id", "robust", "fast-position", "yaw-desaturation"],
        default="robust-id",
    )
    a = p.parse_args()
    ratios, yaw, extra, max_yaw_rate = design(a.design)
    if not BIN.exists():
        sys.exit("build first: cargo build --release -p firmware-sim")
    out = ROOT / a.out
    out.mkdir(parents=True, exist_ok=True)
    rng = random.Random(a.seed)
    # The extra options' own stream: `rng`'s draws are those of `robust`'s at the same seed.
    extra_rng = random.Random(a.seed + 1_000_003)
    rows = []
    start = time.time()
    for i in range(a.draws):
        text, factors = draw_file(rng, a.spread, ratios, yaw, extra, extra_rng, max_yaw_rate)
        path = out / f"draw{i:02}.toml"
        path.write_text(text)
        paper = fly(["run", "--gains", str(path), "--json"])
        matrix = fly(["matrix", "--runs", str(a.runs), "--seed", "1", "--gains", str(path), "--json"])
        ok = paper["completed"] and matrix["completed_fraction"] >= 0.9
        rows.append((i, paper, matrix, ok))
        flown = "completed" if paper["completed"] else f"LOST at {paper['diverged_at_s']:.2f} s"
        print(
            f"[{i + 1}/{a.draws}, {time.time() - start:.0f} s] draw {i}: factors "
            f"{min(factors):.3f}..{max(factors):.3f}; paper flight {flown}; matrix "
            f"{100 * matrix['completed_fraction']:.1f} % completed, "
            f"{100 * matrix['tracked_fraction']:.1f} % tracked; {'pass' if ok else 'FAIL'}",
            flush=True,
        )
    passed = sum(1 for r in rows if r[3])
    completed = sum(1 for r in rows if r[1]["completed"])
    fractions = sorted(r[2]["completed_fraction"] for r in rows)
    n = len(fractions)
    median = (fractions[(n - 1) // 2] + fractions[n // 2]) / 2
    print(
        f"{passed} of {len(rows)} draws pass; {completed} complete the paper flight; matrix "
        f"completed {100 * fractions[0]:.1f} to {100 * fractions[-1]:.1f} %, median "
        f"{100 * median:.1f} %; files in {out}"
    )
    return 0 if passed == len(rows) else 1


if __name__ == "__main__":
    sys.exit(main())
