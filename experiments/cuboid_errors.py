"""``python experiments/cuboid_errors.py [options]``: runs ``drake_hiergrasp.experiments.cuboid_errors``.

The guard keeps spawned worker processes, which import this file, from running it.
"""

from drake_hiergrasp.experiments.cuboid_errors import main

if __name__ == "__main__":
    raise SystemExit(main())
