"""The real-frame benchmark over several draws of the training renders (issue 12).

Reproduce:  .venv/bin/python experiments/real_frames_draws.py --workers 2
       (or .venv/bin/hiergrasp evaluate real-frames-draws [options])
(needs ../shared/real_tabletop; builds one single-object dataset per seed under
data/draws/, about 2 minutes each on 2 workers, kept for reruns)

One benchmark run learns its models from one draw of the renders: the same generator and
settings, one seed. Session 15 measured that the draw alone moves the cuboid rate by up to
5 targets of 45 (73-84 %), more than any change since measured on one draw. This runs the
benchmark (``experiments/real_frames.py``, its defaults) once per seed in ``--seeds`` and
reports each draw and the mean and range over them. The single-object records of a seed
are those of any build with that seed (each record has its own seed, ``plan_jobs``), so
the draw of seed 2017 is the default benchmark's models. The seeds were fixed before any
of these runs: 2017 (the default dataset's), 31 (the development renders') and three
seeds used nowhere else, 8001-8003; nothing is chosen on them.

Writes experiments/results/real_frames_draws.{json,md}, and each draw's benchmark files
under experiments/results/real_frames_draws/.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from drake_hiergrasp.experiments.common import argv_or_sys, command, commit, parser, write
from drake_hiergrasp.experiments.real_frames import DATA

SEEDS = (2017, 31, 8001, 8002, 8003)
"""The draws' render seeds, fixed before the first run."""


def draw_dataset(seed: int, folder: Path, workers: int) -> Path:
    """The single-object dataset of ``seed`` under ``folder`` (built when it is missing or
    was built with other settings)."""
    from drake_hiergrasp.dataset.generate import DatasetConfig, generate
    from drake_hiergrasp.jobs import Runner

    config = DatasetConfig(clutter_per_type=0, novel_per_object=0, seed=seed)
    path = folder / f"renders_s{seed}.h5"
    meta = path.with_suffix(".json")
    want = json.dumps(dataclasses.asdict(config), sort_keys=True, default=str)
    if not path.exists() or not meta.exists() or meta.read_text() != want:
        print(f"building {path} (seed {seed}) ...", flush=True)
        folder.mkdir(parents=True, exist_ok=True)
        generate(config, path, overwrite=True, runner=Runner(workers=workers))
        meta.write_text(want)
    return path


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.0f} %"


def main(argv: list[str] | None = None, prog: str | None = None) -> int:
    """Runs the draws with command-line arguments ``argv`` (default: the process's)."""
    argv = argv_or_sys(argv)
    p = parser(__doc__, prog)
    p.add_argument(
        "--data", type=Path, default=DATA, help=f"the real_tabletop folder (default: {DATA})"
    )
    p.add_argument("--datasets", type=Path, default=Path("data/draws"))
    p.add_argument("--seeds", type=int, nargs="+", default=list(SEEDS))
    p.add_argument("--workers", type=int, default=2, help="worker processes (0: here)")
    args = p.parse_args(argv)
    from drake_hiergrasp.experiments import real_frames

    code = commit()
    folder = args.out / "real_frames_draws"
    draws = {}
    for seed in args.seeds:
        path = draw_dataset(seed, args.datasets, args.workers)
        stem = f"draw_s{seed}"
        (folder / f"{stem}.jsonl").unlink(missing_ok=True)  # this run's own, not a user's
        rc = real_frames.main(
            [
                "--dataset", str(path), "--data", str(args.data), "--out", str(folder),
                "--stem", stem, "--no-pictures", "--workers", str(args.workers),
                "--backbone", args.backbone,
            ]
        )  # fmt: skip
        if rc:
            return rc
        (folder / f"{stem}.jsonl").unlink(missing_ok=True)
        draws[seed] = json.loads((folder / f"{stem}.json").read_text())

    def stat(get) -> dict:
        xs = [get(d) for d in draws.values()]
        xs = [x for x in xs if x is not None]
        if not xs:
            return {"mean": None, "min": None, "max": None}
        return {"mean": float(np.mean(xs)), "min": float(np.min(xs)), "max": float(np.max(xs))}

    def within(d, cm=1.0):
        shifts = [
            t["resolution_shift_cm"] for t in d["targets"] if t["resolution_shift_cm"] is not None
        ]
        return sum(s <= cm for s in shifts) / len(shifts) if shifts else None

    summary = {
        "plausible": {t: stat(lambda d, t=t: d["plausible"][t]) for t in ("cuboid", "cylinder")},
        "plausible_held_out": {
            t: stat(lambda d, t=t: d["plausible_held_out"][t]) for t in ("cuboid", "cylinder")
        },
        "mean_tip_error_cm": stat(lambda d: d["mean_tip_error_cm"]),
        "resolution_shift_within_1cm": stat(within),
        "below_table": int(sum(d["below_table"] for d in draws.values())),
        "crashes": int(sum(d["crashes"] for d in draws.values())),
    }
    lines = [
        f"Real-frame benchmark over {len(draws)} draws of the training renders (commit "
        f"{code}): one benchmark run per render seed, each with models learned from that "
        "seed's single-object renders. Plausible fraction of the targets, all sources and "
        "held-out sources only; mean tip error on the posed targets; share of the 1280x720 "
        "targets whose grasp at 640x360 is within 1 cm.",
        "",
        "| render seed | cuboids | cylinders | cuboids (held out) | cylinders (held out) | "
        "tip error (cm) | within 1 cm at half resolution | below table | crashes |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for seed, d in draws.items():
        pl, ho, te = d["plausible"], d["plausible_held_out"], d["mean_tip_error_cm"]
        lines.append(
            f"| {seed} | {_pct(pl['cuboid'])} | {_pct(pl['cylinder'])} | "
            f"{_pct(ho['cuboid'])} | {_pct(ho['cylinder'])} | "
            f"{'-' if te is None else f'{te:.2f}'} | {_pct(within(d))} | "
            f"{d['below_table']} | {d['crashes']} |"
        )
    s = summary
    rng = {k: s["plausible"][k] for k in ("cuboid", "cylinder")}
    lines.append(
        f"| **mean** (range) | **{_pct(rng['cuboid']['mean'])}** "
        f"({_pct(rng['cuboid']['min'])}-{_pct(rng['cuboid']['max'])}) | "
        f"**{_pct(rng['cylinder']['mean'])}** "
        f"({_pct(rng['cylinder']['min'])}-{_pct(rng['cylinder']['max'])}) | "
        f"{_pct(s['plausible_held_out']['cuboid']['mean'])} | "
        f"{_pct(s['plausible_held_out']['cylinder']['mean'])} | "
        + (
            "-"
            if s["mean_tip_error_cm"]["mean"] is None
            else f"{s['mean_tip_error_cm']['mean']:.2f}"
        )
        + f" | {_pct(s['resolution_shift_within_1cm']['mean'])} | {s['below_table']} | "
        f"{s['crashes']} |"
    )
    out = {
        "commit": code,
        "seeds": list(draws),
        **summary,
        "draws": {
            str(seed): {k: v for k, v in d.items() if k not in ("targets", "code")}
            for seed, d in draws.items()
        },
    }
    write(
        args, "real_frames_draws", out, "\n".join(lines), command("real_frames_draws", argv, prog)
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
