"""Random novel objects for testing only: boxes and cylinders of random sizes in the hand's
range, with new label textures (issue 13's "20 further novel objects").

``generated_objects(seed)`` draws them; ``models/objects/generated_test.yaml`` holds the
committed set (seed ``GENERATED_TEST_SEED``), written by ``write_object_set`` and checked
against a fresh draw by the tests, so the file is what the seed gives. Nothing is ever
chosen on these objects: they are a test set, run by ``grasp_trials.py --generated``.

The size ranges span the training and novel objects' (``models/objects/training.yaml``,
``novel.yaml``): what R2's hand was shown and asked to grasp. A box is grasped across its
thin side (x), so x stays within the hand's pinch; y and z are free within the range.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from drake_hiergrasp.paths import MODELS_DIR
from drake_hiergrasp.scene.objects import ObjectSpec, TextureSpec, validate_object

GENERATED_TEST_SEED = 9137
GENERATED_TEST_SET = MODELS_DIR / "objects" / "generated_test.yaml"

CYLINDER_DIAMETER = (0.060, 0.105)
CYLINDER_HEIGHT = (0.095, 0.180)
BOX_THIN = (0.045, 0.070)
"""A box's x: the thumb-index direction of its grasp (m)."""
BOX_WIDTH = (0.070, 0.170)
BOX_HEIGHT = (0.075, 0.180)
DENSITY = (250.0, 600.0)
"""kg/m³, as the training and novel objects' (their masses over their volumes)."""
MASS = (0.08, 0.45)
FRICTION = (0.8, 0.9)

_SYLLABLES = ("ka", "lo", "mi", "ren", "tu", "zo", "vex", "pra", "nel", "qui", "dor", "sa")


def _name(rng: np.random.Generator, shape: str, k: int) -> tuple[str, str]:
    brand = "".join(rng.choice(_SYLLABLES, size=int(rng.integers(2, 4))))
    return f"gen_{shape}_{k:02d}", brand.capitalize()


def generated_objects(
    seed: int = GENERATED_TEST_SEED, cylinders: int = 10, cuboids: int = 10
) -> list[ObjectSpec]:
    """``cylinders`` cylinders and ``cuboids`` boxes with sizes, masses, frictions and
    label textures (seed, three colours, brand text) drawn from ``seed``."""
    rng = np.random.default_rng(seed)
    out = []
    for shape, n in (("cylinder", cylinders), ("cuboid", cuboids)):
        for k in range(n):
            if shape == "cylinder":
                size = [rng.uniform(*CYLINDER_DIAMETER), rng.uniform(*CYLINDER_HEIGHT)]
                volume = np.pi * size[0] ** 2 / 4 * size[1]
            else:
                size = [rng.uniform(*r) for r in (BOX_THIN, BOX_WIDTH, BOX_HEIGHT)]
                volume = float(np.prod(size))
            mass = float(np.clip(rng.uniform(*DENSITY) * volume, *MASS))
            name, brand = _name(rng, shape, k)
            texture = TextureSpec(
                seed=int(rng.integers(1000, 2**31)),
                colors=[[round(float(c), 2) for c in rng.uniform(0.05, 0.95, 3)] for _ in "abc"],
                text=brand,
            )
            spec = ObjectSpec(
                name=name,
                shape=shape,
                size=[round(float(s), 3) for s in size],
                mass=round(mass, 3),
                friction=round(float(rng.uniform(*FRICTION)), 2),
                texture=texture,
            )
            validate_object(spec, "generated object")
            out.append(spec)
    return out


def object_set_text(specs: list[ObjectSpec], seed: int) -> str:
    """An object-set YAML file's text for ``specs`` (``scene.objects`` schema)."""
    import yaml

    header = (
        f"# Generated novel objects for testing only (seed {seed}): never used to choose\n"
        "# anything. Written by drake_hiergrasp.scene.generated.write_object_set; do not edit\n"
        "# by hand (tests/test_scene.py checks it against a fresh draw).\n"
    )
    body = yaml.safe_dump(
        {"objects": [dataclasses.asdict(s) for s in specs]},
        sort_keys=False,
        width=100,
        default_flow_style=None,
    )
    return header + body


def write_object_set(path: Path = GENERATED_TEST_SET, seed: int = GENERATED_TEST_SEED) -> Path:
    """Writes the generated set of ``seed`` to ``path``."""
    Path(path).write_text(object_set_text(generated_objects(seed), seed))
    return Path(path)


if __name__ == "__main__":
    print(write_object_set())
