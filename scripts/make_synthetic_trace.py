#!/usr/bin/env python3
"""Write configs/traces/walk_synthetic.csv: a synthetic MPU-6050 accelerometer trace of the patch.

The story (16 s at 100 Hz, raw counts of the +-2 g range, 16384 LSB/g):
  0-2 s    standing, the patch worn upright on the chest (IMU +Z up the strips, +X to the
           viewer's right, +Y into the patch);
  2-10 s   walking at 2 steps/s: vertical bounce at the step frequency (0.25 g and a 0.08 g second
           harmonic), a forward surge (0.1 g), a lateral sway at the stride frequency (1 Hz,
           0.08 g) and a +-7 degree tilt sway of the patch at 1 Hz, faded in and out over 0.5 s;
  10-12 s  lying down on the back: the patch tips over backwards (about its X axis) until it
           lies flat, face up, over 1.5 s;
  12-16 s  lying flat: gravity is normal to the patch (the accelerometer reads -1 g on Y) and has
           no in-plane component apart from the sensor's small zero-g offsets.
Sensor model: specific force f = R^T (a - g) in the IMU's axes (a resting accelerometer reads
+1 g pointing up), zero-g offsets of about 10 mg, 3 mg rms white noise, rounding to counts, and
timestamps as a firmware's millis() would print them (starting at 3.217 s, +-1 ms jitter).
It is deterministic (seeded): rerunning the script rewrites the same file.

    python scripts/make_synthetic_trace.py [--out configs/traces/walk_synthetic.csv]
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

LSB_PER_G = 16384.0
RATE = 100.0  # Hz
DURATION = 16.0  # s
STEP_HZ = 2.0  # steps per second (the stride, left + right, is 1 Hz)
T0 = 3.217  # s since boot of the first sample
BIAS_G = np.array([0.012, -0.008, 0.015])  # zero-g offsets, g
NOISE_G = 0.003  # rms, g
SEED = 20240611

HEADER = """\
# SYNTHETIC accelerometer trace for taichi-pbf, written by scripts/make_synthetic_trace.py
# (not a recording). MPU-6050, +-2 g range, raw counts (16384 LSB/g), 100 Hz, t in s.
# Patch worn upright (IMU +Z up the LED strips, +X right, +Y into the patch):
#   0-2 s standing, 2-10 s walking at ~2 Hz with a +-7 deg tilt sway at 1 Hz,
#   10-12 s lying down (the patch tips over backwards), 12-16 s lying flat, face up.
# Use with gravity.trace_units: raw (configs/trace.yaml); the format is docs/gravity.md.
"""


def smoothstep(u):
    u = np.clip(u, 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


def rot_x(a):
    c, s = np.cos(a), np.sin(a)
    z, o = np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1),
                     np.stack([z, s, c], -1)], -2)


def rot_z(a):
    c, s = np.cos(a), np.sin(a)
    z, o = np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1),
                     np.stack([z, z, o], -1)], -2)


def synthesize(seed: int = SEED):
    """(t, counts): t (N,) seconds, counts (N, 3) int raw readings of IMU X, Y, Z."""
    rng = np.random.default_rng(seed)
    n = int(round(DURATION * RATE)) + 1
    k = np.arange(n)
    ms = np.round(T0 * 1000.0 + k * 1000.0 / RATE).astype(np.int64)
    ms[1:-1] += rng.integers(-1, 2, size=n - 2)  # millis() jitter, still strictly increasing
    t = ms / 1000.0
    s = t - T0  # story time

    # World frame: E1 = the viewer's right, E2 = up, E3 = towards the viewer (out of the patch).
    # Upright, the IMU's X, Y, Z are E1, -E3, E2 (Y = Z x X points into the patch).
    r0 = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])  # columns: X, Y, Z
    walk = smoothstep((s - 2.0) / 0.5) * (1.0 - smoothstep((s - 9.5) / 0.5))
    wt = 2.0 * math.pi * STEP_HZ * s
    roll = np.radians(7.0) * walk * np.sin(0.5 * wt + 0.3)  # tilt sway, once per stride
    pitch = np.radians(3.0) * walk * np.sin(wt + 1.1)  # nodding with the steps
    lie = smoothstep((s - 10.5) / 1.5)  # 0 upright .. 1 flat, face up
    rot = rot_x(pitch - lie * (math.pi / 2.0)) @ rot_z(roll) @ r0  # IMU axes in world coords

    acc = np.zeros((n, 3))  # the body's own acceleration, world frame, g
    acc[:, 0] = walk * 0.08 * np.sin(0.5 * wt)  # lateral sway
    acc[:, 1] = walk * (0.25 * np.sin(wt) + 0.08 * np.sin(2.0 * wt + 0.7))  # vertical bounce
    acc[:, 2] = walk * 0.10 * np.sin(wt + 0.8)  # forward surge
    specific = acc + np.array([0.0, 1.0, 0.0])  # f = a - g, with g = -1 g along E2
    reading = np.einsum("nji,nj->ni", rot, specific)  # R^T f: components on the IMU axes
    reading += BIAS_G + rng.normal(0.0, NOISE_G, size=reading.shape)
    counts = np.clip(np.round(reading * LSB_PER_G), -32768, 32767).astype(np.int64)
    return t, counts


def write(path: Path) -> None:
    t, counts = synthesize()
    lines = [HEADER.rstrip("\n"), "t,ax,ay,az"]
    lines += [f"{ti:.3f},{a},{b},{c}" for ti, (a, b, c) in zip(t, counts, strict=True)]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")


def main(argv=None) -> None:
    root = Path(__file__).resolve().parent.parent
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=root / "configs/traces/walk_synthetic.csv")
    args = parser.parse_args(argv)
    write(args.out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
