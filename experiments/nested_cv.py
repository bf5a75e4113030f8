"""``python experiments/nested_cv.py [options]``: runs ``drake_hiergrasp.experiments.nested_cv``.

The guard keeps spawned worker processes, which import this file, from running it.
"""

from drake_hiergrasp.experiments.nested_cv import main

if __name__ == "__main__":
    raise SystemExit(main())
