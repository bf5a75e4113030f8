"""``python experiments/cross_validation.py [options]``: runs ``drake_hiergrasp.experiments.cross_validation``.

The guard keeps spawned worker processes, which import this file, from running it.
"""

from drake_hiergrasp.experiments.cross_validation import main

if __name__ == "__main__":
    raise SystemExit(main())
