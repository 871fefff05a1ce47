"""Train a small network to read the crop row's angle from a virtual view (Paper V), on the CPU.

    pip install -e '.[train]'
    autolabel split DATASET --by section            # views inherit their frame's split
    python examples/train_heading.py DATASET -o RUN [--epochs N] [--size WxH] [--seed S]
    autolabel evaluate DATASET --views-predictions RUN/views_predictions.csv -o RUN/evaluation

DATASET is a dataset folder with views (`autolabel views`) or the Hugging Face export of its
views (`autolabel export --format hf --table views`). The network regresses `row_angle_deg`
(L1 loss on the angle in units of 10°, images mirrored at random with the angle negated) and
stops when the val split's mean absolute error has not improved for `--patience` epochs. It
writes `RUN/views_predictions.csv` for the test split (val where there is none): `view_id`,
the predicted `row_angle_deg` and its `class` (left / straight / right, by the views stage's
class bins from `dataset.json`, else `--class-bins`), and `RUN/training.json`.
"""

from __future__ import annotations

import argparse
import csv
import io
import itertools
import json
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn
from train_common import (
    Split,
    TrainError,
    clock,
    load_splits,
    parse_size,
    run_main,
    run_record,
    seed_everything,
    train_loop,
    write_json,
)

from autolabel.atomic import write_bytes
from autolabel.label.views import angle_class

SCALE_DEG = 10.0  # the network's output unit


class HeadingNet(nn.Module):
    """Four stride-2 convolutions, then a linear read-out of the whole 1/16-size map."""

    def __init__(self, size: tuple[int, int], width: int = 16) -> None:
        super().__init__()
        chans, layers = [3, width, 2 * width, 2 * width, 4 * width], []
        for cin, cout in itertools.pairwise(chans):
            layers += [nn.Conv2d(cin, cout, 3, 2, 1, bias=False), nn.BatchNorm2d(cout), nn.ReLU()]
        self.features = nn.Sequential(*layers)
        w, h = size
        cells = (-(-w // 16)) * (-(-h // 16))
        self.head = nn.Sequential(nn.Flatten(), nn.Dropout(0.3), nn.Linear(chans[-1] * cells, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Return the row angles (N,) in units of SCALE_DEG of images (N, 3, h, w) in [0, 1]."""
        return self.head(self.features(x - 0.5))[:, 0]


def angles(split: Split) -> torch.Tensor:
    """Return the split's row angles, degrees."""
    return torch.tensor([float(r["row_angle_deg"]) for r in split.rows])


def class_bins(dataset: Path, given: str | None) -> tuple[float, float]:
    """Return the class bins: --class-bins, else the views stage's, else (-5, 5)."""
    if given:
        low, high = (float(v) for v in given.split(","))
        return low, high
    manifest = dataset / "dataset.json"
    if manifest.is_file():
        views = json.loads(manifest.read_text()).get("stages", {}).get("views") or {}
        bins = views.get("params", {}).get("sampling", {}).get("class_bins")
        if bins:
            return float(bins[0]), float(bins[1])
    return -5.0, 5.0


def main(argv: list[str] | None) -> None:
    """Parse the command line, train, write the view predictions and training.json."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("dataset", type=Path, help="dataset folder with views, or its views export")
    p.add_argument("-o", "--output", type=Path, required=True, help="the run folder")
    p.add_argument("--epochs", type=int, default=60, help="most epochs [60]")
    p.add_argument("--size", default="128x96", help="training size WxH [128x96]")
    p.add_argument("--seed", type=int, default=0, help="seed of every draw [0]")
    p.add_argument("--batch", type=int, default=16, help="batch size [16]")
    p.add_argument("--lr", type=float, default=3e-3, help="peak learning rate [0.003]")
    p.add_argument("--patience", type=int, default=15, help="epochs without a better val [15]")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads [torch's]")
    p.add_argument("--class-bins", default=None, help="LOW,HIGH degrees [the views stage's]")
    p.add_argument("-q", "--quiet", action="store_true", help="no per-epoch lines")
    a = p.parse_args(argv)
    if a.epochs < 1 or a.batch < 1 or a.patience < 1:
        raise TrainError("--epochs, --batch and --patience must be at least 1")
    size, bins = parse_size(a.size), class_bins(a.dataset, a.class_bins)
    log = (lambda s: None) if a.quiet else print
    seed_everything(a.seed, a.threads)
    wall0, cpu0 = clock()
    splits = load_splits(a.dataset, "views", size, masks=False)
    for name, s in splits.items():
        keep = [i for i, r in enumerate(s.rows) if r.get("row_angle_deg") is not None]
        for attr in ("ids", "recordings", "sizes", "images", "rows"):
            setattr(s, attr, [getattr(s, attr)[i] for i in keep])
        if name != "test" and not s:
            raise TrainError(f"{a.dataset}: no {name} views with a row angle")
    train, val = splits["train"], splits["val"]
    held_name = "test" if splits["test"] else "val"
    x_train, y_train = train.image_tensor(), angles(train) / SCALE_DEG
    x_val, y_val = val.image_tensor(), angles(val) / SCALE_DEG
    model = HeadingNet(size)
    g = torch.Generator().manual_seed(a.seed)

    def step(idx: torch.Tensor) -> torch.Tensor:
        flip = torch.rand(len(idx), generator=g) < 0.5
        images = torch.where(flip.view(-1, 1, 1, 1), x_train[idx].flip(3), x_train[idx])
        target = torch.where(flip, -y_train[idx], y_train[idx])
        return F.l1_loss(model(images), target)

    def predict(images: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            return torch.cat([model(chunk) for chunk in images.split(64)])

    def evaluate() -> tuple[float, float]:
        loss = float(F.l1_loss(predict(x_val), y_val))
        return loss, -loss * SCALE_DEG  # score: minus the MAE in degrees

    wall1, cpu1 = clock()
    history = train_loop(
        model, step, evaluate, len(train), a.epochs, a.batch, a.patience, a.lr, a.seed, log
    )
    wall2, cpu2 = clock()
    held = splits[held_name]
    predicted = (predict(held.image_tensor()) * SCALE_DEG).tolist()
    text = io.StringIO()
    out = csv.writer(text, lineterminator="\n")
    out.writerow(["view_id", "row_angle_deg", "class"])
    for view_id, angle in zip(held.ids, predicted, strict=True):
        out.writerow([view_id, f"{angle:.4f}", angle_class(angle, bins)])
    write_bytes(a.output / "views_predictions.csv", text.getvalue().encode())
    mae = float(np.mean(np.abs(np.array(predicted) - angles(held).numpy())))
    record = run_record(a, size, splits, model, history)
    record["settings"] |= {
        "model": "HeadingNet",
        "class_bins": list(bins),
        "loss": f"L1 on row_angle_deg / {SCALE_DEG}",
        "augment": "mirror (angle negated)",
    }
    record |= {
        "val_mae_deg": [-s for s in history.val_score],
        "predictions": {"split": held_name, "file": "views_predictions.csv", "views": len(held)},
        "held_out_mae_deg": mae,
        "time_s": {"read": wall1 - wall0, "train": wall2 - wall1},
        "cpu_s": {"read": cpu1 - cpu0, "train": cpu2 - cpu1},
    }
    write_json(a.output / "training.json", record)
    print(
        f"trained {len(history.train_loss)} epochs (best {history.best_epoch}) in "
        f"{wall2 - wall1:.0f} s ({cpu2 - cpu1:.0f} CPU-s); {held_name} row angle MAE "
        f"{mae:.2f} deg over {len(held)} views; predictions in {a.output / 'views_predictions.csv'}"
    )


if __name__ == "__main__":
    run_main(main)
