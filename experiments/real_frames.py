"""``python experiments/real_frames.py [options]``: runs ``drake_hiergrasp.experiments.real_frames``.

The guard keeps spawned worker processes, which import this file, from running it.
"""

from drake_hiergrasp.experiments.real_frames import main

if __name__ == "__main__":
    raise SystemExit(main())
