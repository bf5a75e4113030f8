"""``python experiments/cuboid_ablation.py [options]``: runs ``drake_hiergrasp.experiments.cuboid_ablation``.

The guard keeps spawned worker processes, which import this file, from running it.
"""

from drake_hiergrasp.experiments.cuboid_ablation import main

if __name__ == "__main__":
    raise SystemExit(main())
