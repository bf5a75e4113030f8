"""``python experiments/comparison.py [options]``: runs ``drake_hiergrasp.experiments.comparison``.

The guard keeps spawned worker processes, which import this file, from running it.
"""

from drake_hiergrasp.experiments.comparison import main

if __name__ == "__main__":
    raise SystemExit(main())
