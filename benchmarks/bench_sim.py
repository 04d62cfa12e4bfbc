"""Synthetic world benchmark: 640x480 depth + colour frames per second on one core.

    .venv/bin/python benchmarks/bench_sim.py [--seconds 10]

Target (issue #3): >= 30 fps with 2 people in the scene, pure numpy, one core (the process is
pinned to one). Measures the renderer alone (two people walking and turning their heads in
the box-choice room), and whole simulation steps (behaviour, render, ground truth) of
scenarios with two people.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # `python benchmarks/bench_sim.py`

from benchmarks._common import Row, one_core
from pipelines.sim.camera import NoisePool
from pipelines.sim.people import PersonPose, population
from pipelines.sim.run import SimConfig, Simulation


def bench_render(seconds: float) -> tuple[float, float]:
    sim = Simulation(SimConfig("box-choice", seconds=60, seed=0))
    world, rig = sim.world, sim.scenario.rigs[0]
    T = rig.T_base_camera(*sim.scenario.face(1.2))
    noise = NoisePool(np.random.default_rng(0))
    n_bodies = len(population("test"))
    times = []
    t_end = time.perf_counter() + seconds
    i = 0
    while time.perf_counter() < t_end:
        s = i / 30
        poses = {
            0: PersonPose(1.5, 0.1 * np.sin(s), np.pi, head_yaw_rad=0.6 * np.sin(s * 1.3)),
            1 % n_bodies: PersonPose(
                3.0, -1.5 + (s * 0.8) % 3.0, np.pi / 2, head_yaw_rad=-0.5, posture="walking", gait_phase_rad=s * 5
            ),
        }
        t0 = time.perf_counter()
        world.render(rig, T, poses, noise)
        times.append(time.perf_counter() - t0)
        i += 1
    ms = np.array(times[3:]) * 1e3  # the first frames fill the static cache
    return float(1e3 / ms.mean()), float(np.percentile(ms, 95))


def bench_steps(name: str, seconds: float) -> float:
    sim = Simulation(SimConfig(name, seconds=600, seed=0, people=2))
    for _ in range(3):
        sim.step()
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        sim.step()
        n += 1
    return n / (time.perf_counter() - t0)


def rows(seconds: float = 3.0, scenarios: tuple[str, ...] = ("box-choice",)) -> list[Row]:
    """Render and whole-step rates, one core, each next to real time (30 frames/s)."""
    with one_core():
        fps, p95 = bench_render(seconds)
        out = [
            Row(
                "sim",
                "render 640×480 depth + colour, 2 people",
                fps,
                "frames/s",
                "real time 30 frames/s",
                fps / 30,
                f"one core, p95 {p95:.1f} ms; target ≥ 1×",
            )
        ]
        for name in scenarios:
            rate = bench_steps(name, seconds)
            out.append(Row("sim", f"whole step: {name}, 2 people", rate, "frames/s", "real time", rate / 30))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=10.0, help="seconds per measurement (default 10)")
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    print(f"# synthetic world, 640x480 depth + colour, pinned to CPU {os.sched_getaffinity(0)}\n")
    fps, p95 = bench_render(args.seconds)
    print("| what | frames/s | p95 ms/frame |")
    print("|---|---|---|")
    print(f"| render, 2 people (1.5 m, 3 m) | {fps:.1f} | {p95:.1f} |")
    for name in ("box-choice", "elevator-foyer", "ja-drinks"):
        print(f"| whole step: {name}, 2 people | {bench_steps(name, args.seconds):.1f} | |")


if __name__ == "__main__":
    main()
