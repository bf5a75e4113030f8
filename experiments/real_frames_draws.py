"""``python experiments/real_frames_draws.py [options]``: runs ``drake_hiergrasp.experiments.real_frames_draws``.

The guard keeps spawned worker processes, which import this file, from running it.
"""

from drake_hiergrasp.experiments.real_frames_draws import main

if __name__ == "__main__":
    raise SystemExit(main())
