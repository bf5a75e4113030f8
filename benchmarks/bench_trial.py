"""Grasp-trial speed: realtime factor of simulated trials and where a trial's time goes.

Reproduce:  .venv/bin/python benchmarks/bench_trial.py [--steps 0.005] [--records 0 25]
            [--hand-contact hydroelastic pinch point] [--models-dir data/models]
            [--guard on off]
(needs data/r2_grasps.h5 and data/models/{cylinder,cuboid}.npz: run
experiments/grasp_trials.py once, or 'hiergrasp train')

Per trial: the realtime factor as ``TrialResult.realtime_factor`` defines it (simulated time
over the wall time after perception, the diagram's building included), the simulated time
over the wall and the CPU time spent in ``Simulator.AdvanceTo`` (the CPU one steadier on a
machine shared with other work), and the trial's wall time split into: building the diagram and
perceiving (the controller's targets at the start), the controller's Python code (the
sequencer's periodic step, the desired-state output, the gravity feed-forward), the trial
loop's contact sampling (``robot_contact`` on the plant's contact results), and the rest of
``Simulator.AdvanceTo``: Drake's C++ plant step (contact geometry, hydroelastic surfaces,
the SAP solve, the PD actuators). The Python parts are timed by wrapping their functions.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import time
from collections import defaultdict

import torch
from pydrake.systems.analysis import Simulator

from drake_hiergrasp.control import grasp_controller, gravity, sequencer
from drake_hiergrasp.control.config import controller_for
from drake_hiergrasp.dataset.store import GraspDataset
from drake_hiergrasp.features.model_io import load_model
from drake_hiergrasp.perception.backbones import make_backbone
from drake_hiergrasp.robot.r2 import HAND_CONTACTS
from drake_hiergrasp.scene.objects import load_object_set
from drake_hiergrasp.trials import TrialConfig, placed_object, run_trial

TIMERS: dict[str, float] = defaultdict(float)
CPU: dict[str, float] = defaultdict(float)


class TimedSimulator(Simulator):
    """``Simulator`` timing ``Initialize`` (the trial's perception) and ``AdvanceTo``."""

    def Initialize(self, *a, **k):  # noqa: N802 (Drake's name)
        return _clock("perception (Initialize)", super().Initialize, *a, **k)

    def AdvanceTo(self, *a, **k):  # noqa: N802 (Drake's name)
        return _clock("AdvanceTo", super().AdvanceTo, *a, **k)


def _clock(label: str, fn, *a, **k):
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        return fn(*a, **k)
    finally:
        TIMERS[label] += time.perf_counter() - t0
        CPU[label] += time.process_time() - c0


def _timed(owner, name: str, label: str) -> None:
    """Wraps ``owner.name`` so that its wall time adds to ``TIMERS[label]``."""
    fn = getattr(owner, name)

    def wrapper(*a, **k):
        return _clock(label, fn, *a, **k)

    setattr(owner, name, wrapper)


def main() -> None:
    import drake_hiergrasp.trials as trials

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dataset", default="data/r2_grasps.h5")
    p.add_argument("--models-dir", default="data/models")
    p.add_argument("--steps", type=float, nargs="+", default=[0.005])
    p.add_argument("--records", type=int, nargs="+", default=[0, 25], help="novel records")
    p.add_argument(
        "--hand-contact",
        nargs="+",
        default=list(HAND_CONTACTS),
        choices=HAND_CONTACTS,
        help="how the hand touches, to compare (TrialConfig.hand_contact)",
    )
    p.add_argument(
        "--guard",
        nargs="+",
        default=["on"],
        choices=["on", "off"],
        help="the guarded descent (ControllerConfig.arm.clearance) on, or off, to compare",
    )
    args = p.parse_args()
    # Before any diagram is built: the systems bind these methods when they declare ports.
    _timed(sequencer.GraspSequencer, "step", "controller: sequencer step")
    _timed(grasp_controller.SequencedGraspController, "_calc_desired", "controller: output")
    _timed(gravity.GravityCompensation, "_calc_actuation", "gravity feed-forward")
    _timed(trials, "robot_contact", "trial loop: contact sampling")
    _timed(trials, "build_grasp_diagram", "building the diagram")
    trials.Simulator = TimedSimulator
    torch.set_num_threads(2)
    net = make_backbone()
    specs = load_object_set("novel")
    ds = GraspDataset.open(args.dataset)
    novel = ds.select(split="novel")
    rows = []
    for k in args.records:
        r = ds[novel[k]]
        model = load_model(f"{args.models_dir}/{r.object_type}.npz")
        for dt, contact, guard in itertools.product(args.steps, args.hand_contact, args.guard):
            controller = controller_for(r.object_type)
            if guard == "off":
                controller.arm = dataclasses.replace(controller.arm, clearance=0.0)
            cfg = TrialConfig(
                object_name=r.object_name,
                pose=placed_object(specs[r.object_name], r.X_WO),
                time_step=dt,
                hand_contact=contact,
                controller=controller,
            )
            TIMERS.clear()
            CPU.clear()
            res = run_trial(cfg, model, net)
            sim = res.sim_time
            adv, adv_cpu = TIMERS.pop("AdvanceTo"), CPU.pop("AdvanceTo")
            inside = sum(v for k, v in TIMERS.items() if k.startswith(("controller", "gravity")))
            parts = dict(TIMERS) | {"Drake C++ plant step (the rest of AdvanceTo)": adv - inside}
            rows.append(
                (r.record_id, dt, f"{contact}, guard {guard}", res, sim / adv, sim / adv_cpu)
                + (parts, res.wall_time)
            )
    print(
        "| record | time step (s) | hand contact, guarded descent | success | realtime factor (trial) | in AdvanceTo, wall "
        "| in AdvanceTo, CPU | where the trial's wall time goes |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for rec, dt, contact, res, rtf_sim, rtf_cpu, parts, wall in rows:
        split = ", ".join(f"{k} {100 * v / wall:.0f} %" for k, v in parts.items())
        print(
            f"| {rec} | {dt} | {contact} | {res.success} | {res.realtime_factor:.2f} | {rtf_sim:.2f} | "
            f"{rtf_cpu:.2f} | {wall:.1f} s: {split} |"
        )


if __name__ == "__main__":
    main()
