"""``python experiments/layer_mapping.py [options]``: runs ``drake_hiergrasp.experiments.layer_mapping``.

The guard keeps spawned worker processes, which import this file, from running it.
"""

from drake_hiergrasp.experiments.layer_mapping import main

if __name__ == "__main__":
    raise SystemExit(main())
