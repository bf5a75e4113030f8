"""Writes the notebooks under notebooks/ from the cells below (so they stay reviewable as
code). Run: .venv/bin/python tools/write_notebooks.py  (--check: fail if they are stale)."""

import sys
from pathlib import Path

import nbformat

NB = Path(__file__).resolve().parents[1] / "notebooks"

FEATURES = [
    (
        "md",
        """# Hierarchical CNN features on the R2 grasping dataset

Learn the hierarchical features of one grasp type from demonstrations, look at the tree,
at one feature's location maps (conv-5 → conv-4 → conv-3), and at grasp points predicted
on a new frame (paper Figs. 6-8). Small settings by default; set `DATASET` to
`data/r2_grasps.h5` (build it with `hiergrasp dataset build`) for the full dataset.""",
    ),
    (
        "code",
        """import os
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import torch

from drake_hiergrasp.dataset.generate import generate, small_config
from drake_hiergrasp.dataset.store import GraspDataset
from drake_hiergrasp.features.learning import FeatureLearner
from drake_hiergrasp.features.prediction import predict
from drake_hiergrasp.features.tracing import Tracer
from drake_hiergrasp.figures import feature_tree, location_maps, prediction_image
from drake_hiergrasp.perception.backbones import make_backbone
from drake_hiergrasp.perception.masked_cnn import perceive

torch.set_num_threads(2)
DATASET = Path(os.environ.get("HIERGRASP_DATASET", "data/r2_grasps_small.h5"))
GRASP_TYPE = "cylinder"
OUT = Path(os.environ.get("HIERGRASP_NOTEBOOK_OUT", "results/notebook_features"))
OUT.mkdir(parents=True, exist_ok=True)
if not DATASET.exists():
    generate(small_config(), DATASET)""",
    ),
    (
        "code",
        """net = make_backbone()
ds = GraspDataset.open(DATASET)
train = [ds[i] for i in ds.select(grasp_type=GRASP_TYPE, split="single")]
model = FeatureLearner(net).learn(train)
print(f"learned from {len(train)} demonstrations; conv-5 filters {model.conv5}")
for e, em in model.effectors.items():
    print(e, em.features[:5], "...")""",
    ),
    (
        "code",
        """plt.imshow(plt.imread(feature_tree(model, OUT / "feature_tree.png")))
plt.axis("off");""",
    ),
    (
        "code",
        """test = [ds[i] for i in ds.select(grasp_type=GRASP_TYPE, split="novel")][0]
tracer = Tracer(net, perceive(test.frame, net, model.perception))
feature = tuple(model.effectors["thumb_tip"].features[0])
plt.figure(figsize=(14, 4))
plt.imshow(plt.imread(location_maps(tracer, feature, OUT / "location_maps.png")))
plt.axis("off");""",
    ),
    (
        "code",
        """pred = predict(model, net, test.frame)
err = {e: 100 * np.linalg.norm(pred.points_C[e] - test.targets_C[e]) for e in pred.points_C}
print(test.record_id, {e: f"{v:.1f} cm" for e, v in err.items()})
plt.figure(figsize=(8, 6))
plt.imshow(prediction_image(test.frame.color, test.frame.K, pred))
plt.axis("off");""",
    ),
]

TRIAL = [
    (
        "md",
        """# A grasp trial in Drake, with meshcat

The whole diagram: R2's head camera renders the table, the masked CNN perceiver and the
hierarchical-feature locator find the learned features, the grasp-point generator turns
their votes into targets, and the sequenced controller pre-shapes (arm, then hand), closes
and lifts. Meshcat shows it live (open the printed URL) and the recording is saved as a
standalone HTML file you can play back.""",
    ),
    (
        "code",
        """import os
from pathlib import Path

import torch
from pydrake.geometry import Meshcat

from drake_hiergrasp.dataset.generate import generate, small_config
from drake_hiergrasp.dataset.store import GraspDataset
from drake_hiergrasp.features.learning import FeatureLearner
from drake_hiergrasp.perception.backbones import make_backbone
from drake_hiergrasp.scene.objects import load_object_set
from drake_hiergrasp.trials import TrialConfig, placed_object, run_trial

torch.set_num_threads(2)
DATASET = Path(os.environ.get("HIERGRASP_DATASET", "data/r2_grasps_small.h5"))
OUT = Path(os.environ.get("HIERGRASP_NOTEBOOK_OUT", "results/notebook_trial"))
OUT.mkdir(parents=True, exist_ok=True)
if not DATASET.exists():
    generate(small_config(), DATASET)
net = make_backbone()
ds = GraspDataset.open(DATASET)
records = [ds[i] for i in ds.select(grasp_type="cylinder", split="single")]
model = FeatureLearner(net).learn(records)""",
    ),
    (
        "code",
        """meshcat = Meshcat()  # open this URL in a browser to watch live
r = records[0]
spec = load_object_set("training")[r.object_name]
config = TrialConfig(
    object_name=r.object_name,
    object_set="training",
    pose=placed_object(spec, r.X_WO),
    meshcat=True,
    html=str(OUT / "trial.html"),
)
result = run_trial(config, model, net, meshcat=meshcat)
print("success" if result.success else f"failure: {result.reason}")
print(f"lifted {100 * result.lift:.1f} cm; realtime factor {result.realtime_factor:.2f}")
print("modes:", result.modes)""",
    ),
    (
        "code",
        """from IPython.display import IFrame

print(f"recording: {result.html}")
IFrame(result.html, width=800, height=500)""",
    ),
]


def build(cells):
    nb = nbformat.v4.new_notebook()
    nb.metadata["kernelspec"] = {
        "name": "python3",
        "display_name": "Python 3",
        "language": "python",
    }
    for kind, src in cells:
        nb.cells.append(
            nbformat.v4.new_markdown_cell(src) if kind == "md" else nbformat.v4.new_code_cell(src)
        )
    for i, c in enumerate(nb.cells):
        c["id"] = f"cell-{i}"
    return nbformat.writes(nb) + "\n"


def main() -> int:
    stale = []
    for name, cells in (
        ("01_hierarchical_features.ipynb", FEATURES),
        ("02_grasp_trial.ipynb", TRIAL),
    ):
        text = build(cells)
        path = NB / name
        if "--check" in sys.argv:
            if not path.exists() or path.read_text() != text:
                stale.append(name)
        else:
            path.write_text(text)
    if stale:
        print(f"stale notebooks {stale}: run tools/write_notebooks.py")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
