"""Scene benchmarks: head-camera render time and simulation realtime factor.

Reproduce:  .venv/bin/python benchmarks/bench_scene.py [--repeats 10]

Prints a Markdown table. One color+depth render = both images of the 640x480 head camera
for a fresh context (nothing cached), after one warm-up render.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from pydrake.systems.analysis import Simulator

from drake_hiergrasp.control.position import add_constant_joint_command
from drake_hiergrasp.robot.r2 import ARM_READY_POSE
from drake_hiergrasp.scene.build import build_scene
from drake_hiergrasp.scene.scenario import load_scenario
from drake_hiergrasp.sensing.rgbd import add_rgbd_sensor, read_frame


def bench_render(repeats: int) -> list[float]:
    scenario = load_scenario("default")
    scene = build_scene(scenario)
    sensor = add_rgbd_sensor(scene.builder, scene)
    diagram = scene.builder.Build()
    read_frame(sensor, sensor.GetMyContextFromRoot(diagram.CreateDefaultContext()), scenario.camera)
    times = []
    for _ in range(repeats):
        context = diagram.CreateDefaultContext()
        t0 = time.perf_counter()
        read_frame(sensor, sensor.GetMyContextFromRoot(context), scenario.camera)
        times.append(time.perf_counter() - t0)
    return times


def bench_simulation(seconds: float) -> float:
    scene = build_scene(load_scenario("default"))
    q_hand = np.array([-0.6, 1.2, 1.0, 1.0, 0.0, 1.4, 1.4, 0.0, 1.4, 1.4, 2.5, 2.5])
    add_constant_joint_command(scene.builder, scene, ARM_READY_POSE, q_hand)
    simulator = Simulator(scene.builder.Build())
    simulator.Initialize()
    t0 = time.perf_counter()
    simulator.AdvanceTo(seconds)
    return seconds / (time.perf_counter() - t0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=10)
    args = parser.parse_args()
    render = bench_render(args.repeats)
    rtf = bench_simulation(2.0)
    print("| benchmark | median | min | max |")
    print("|---|---|---|---|")
    print(
        f"| head camera color+depth render 640x480 (ms) | {1000 * np.median(render):.1f} "
        f"| {1000 * min(render):.1f} | {1000 * max(render):.1f} |"
    )
    print(f"| R2 holding a pose, hand closed, 2 s sim (realtime factor) | {rtf:.2f} | | |")


if __name__ == "__main__":
    main()
