#!/usr/bin/env python3
"""The simulator's species calibration check (sim-physics.md section 7) on a built dataset version.

Reads the version's single-array windows (every split: a calibration uses all trials) and scores
species from one array's 3 s window with a reference model, 5-fold cross-validation grouped by
trial so that no trial is both fitted and scored:

  reference  gradient boosting on the per-channel window means of the six MOx channels as
             channel/sum ratios, their total (log), HCHO over the MOx total, and the array id;
  guards     the same model on temperature and humidity alone, on total magnitude alone and on
             the array id alone, which must stay near chance (magnitude: at most 35 %).

Prints a table (or --json) with the scores and the reference's row-normalised confusion matrix.
Needs numpy, pyarrow and scikit-learn (not CI packages: this is a tool, not a test).

  scensory collect examples/campaign.toml --out runs/cal --sim --unattended
  scensory dataset build --recordings runs/cal/recordings --store runs/cal/datasets --name cal
  python3 benches/sim_calibration.py runs/cal/datasets/cal/v0001
"""

import argparse
import glob
import json
import os
import sys

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from sklearn.ensemble import HistGradientBoostingClassifier
from sklearn.metrics import confusion_matrix
from sklearn.model_selection import GroupKFold, cross_val_predict

STEPS, CHANNELS, MOX = 30, 9, 6
HUMIDITY, TEMPERATURE, HCHO = 7, 8, 6


def load(version_dir):
    files = sorted(glob.glob(os.path.join(version_dir, "windows_single", "split=*", "*.parquet")))
    if not files:
        sys.exit(f"{version_dir}: no windows_single/split=*/*.parquet files (is this a version folder?)")
    t = pa.concat_tables(
        [pq.read_table(f, columns=["trial_id", "array_id", "species", "features"]) for f in files]
    )
    x = np.asarray(t.column("features").combine_chunks().flatten(), dtype=np.float64)
    x = x.reshape(t.num_rows, STEPS, CHANNELS)
    return (
        x,
        np.asarray(t.column("species").to_pylist()),
        np.asarray(t.column("trial_id").to_pylist()),
        np.asarray(t.column("array_id").to_pylist(), dtype=np.float64),
    )


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("version", help="a dataset version folder, e.g. STORE/NAME/v0001")
    ap.add_argument("--json", action="store_true", help="print JSON instead of a table")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    x, species, trials, array = load(args.version)
    classes = sorted(set(species))
    y = np.array([classes.index(s) for s in species])
    means = x.mean(axis=1)
    mox = means[:, :MOX]
    total = np.clip(mox.sum(axis=1), 1e-6, None)
    magnitude = np.log(total + 1e-3)

    folds = min(5, len(set(trials)))

    def score(features):
        model = HistGradientBoostingClassifier(max_iter=200, random_state=args.seed)
        pred = cross_val_predict(model, features, y, cv=GroupKFold(folds), groups=trials)
        return float((pred == y).mean()), pred

    reference, pred = score(np.c_[mox / total[:, None], magnitude, means[:, HCHO] / total, array])
    guards = {
        "temperature_humidity": score(means[:, [HUMIDITY, TEMPERATURE]])[0],
        "magnitude": score(magnitude[:, None])[0],
        "array_id": score(array[:, None])[0],
    }
    confusion = confusion_matrix(y, pred, labels=range(len(classes)), normalize="true")
    out = {
        "version": args.version,
        "windows": int(len(y)),
        "trials": int(len(set(trials))),
        "chance": 1.0 / len(classes),
        "reference_accuracy": reference,
        "guards": guards,
        "classes": classes,
        "confusion": confusion.round(4).tolist(),
    }
    if args.json:
        print(json.dumps(out, indent=2))
        return
    print(f"{args.version}: {out['windows']} windows from {out['trials']} trials, chance {out['chance']:.0%}")
    print(f"reference (ratios + magnitude + array id)  {reference:6.1%}   target 60-80 %")
    for name, acc in guards.items():
        print(f"guard: {name:<30} {acc:6.1%}")
    print("confusion (% of each true class; rows true, columns predicted)")
    width = max(len(c) for c in classes)
    print(" " * (width + 2) + " ".join(f"{c[:7]:>7}" for c in classes))
    for c, row in zip(classes, confusion):
        print(f"{c:<{width}}  " + " ".join(f"{100 * v:7.0f}" for v in row))


if __name__ == "__main__":
    main()
