"""``python experiments/grasp_trials.py [options]``: runs ``drake_hiergrasp.experiments.grasp_trials``.

The guard keeps spawned worker processes, which import this file, from running it.
"""

from drake_hiergrasp.experiments.grasp_trials import main

if __name__ == "__main__":
    raise SystemExit(main())
