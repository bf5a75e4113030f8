#!/usr/bin/env bash
# Regenerates every results file that tests/test_provenance.py checks against the code it
# measured, and the real-frame draws: the datasets and models first (a model carries its
# perception settings), then each experiment with the command recorded in its file.
# About 80 minutes on a 2-core machine; run it from a checkout's root after
# ./scripts/setup.sh, with ../shared/real_tabletop beside the checkout. It replaces the
# files under data/ that it builds (generated data) and the results under
# experiments/results/ (commit them, or `git checkout` them back).
set -euo pipefail
cd "$(dirname "$0")/.."
P=.venv/bin/python
H=.venv/bin/hiergrasp
set -x
$H dataset build --paper --workers 2 --force
$H dataset build --workers 2 --force
$H dataset build --seed 31 --workers 2 --out data/dev_s31.h5 --force
$H dataset build --paper --seed 31 --workers 2 --out data/dev_paper_s31.h5 --force
mkdir -p data/models_paper data/models_real2
for t in cuboid cylinder; do
  $H train --dataset data/r2_grasps_paper.h5 --type $t --out data/models_paper/$t.npz --force
  $H train --dataset data/r2_grasps.h5 --type $t --out data/models_real2/$t.npz --force
done
$P experiments/real_frames.py --workers 2
$P experiments/real_frames.py --dataset data/dev_s31.h5 --stem real_frames_renders_s31 --no-pictures --workers 2
$P experiments/real_frames.py --workers 2 --contact on --no-pictures --models-dir data/models_real2 --stem real_frames_contact
$P experiments/real_frames.py --with-real-demos --stem real_frames_real_demos --workers 2 --no-pictures
$P experiments/cross_validation.py --dataset data/r2_grasps_paper.h5
# The realistic renders' Table I: its own folder, then renamed (as its file's header says).
tmp=$(mktemp -d)
$P experiments/cross_validation.py --dataset data/r2_grasps.h5 --out "$tmp"
for ext in json md; do
  sed -e "s#$tmp#<folder>#g" \
      -e 's#--out <folder> -->#--out <folder>  (the realistic renders; the file renamed from cross_validation.md) -->#' \
      "$tmp/cross_validation.$ext" > experiments/results/cross_validation_realistic.$ext
done
rm -r "$tmp"
$P experiments/comparison.py --dataset data/r2_grasps_paper.h5
$P experiments/nested_cv.py --dataset data/r2_grasps_paper.h5 --candidates default no-anchor top20
T="experiments/grasp_trials.py --workers 2 --dataset data/r2_grasps_paper.h5 --models-dir data/models_paper"
for set in --development --validation "" --oracle --test --generated; do
  $P $T $set
done
$P experiments/real_frames_draws.py --workers 2
