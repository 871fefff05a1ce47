"""Train a small crop-row segmentation network from scratch on an autolabel dataset (CPU).

    pip install -e '.[train]'                      # torch + torchvision (CPU is enough)
    autolabel split DATASET --by section           # train / val / test without leakage
    python examples/train_segmentation.py DATASET -o RUN [--epochs N] [--size WxH] [--seed S]
    autolabel evaluate DATASET --predictions RUN/predictions -o RUN/evaluation

DATASET is a dataset folder or its Hugging Face export (`autolabel export --format hf`).
The network learns the masks of the train split (0 background, 1 crop, 2 lane; 255, the
project stage's `--ignore-band`, is left out of the loss), weighted per class by the inverse
square root of its share of the train pixels, and stops when the val split's mean crop/lane IoU
has not improved for `--patience` epochs (the best epoch's weights are kept). It then writes a
class-id PNG per frame of the test split (val where there is none) at the frame's own size,
`RUN/predictions/<recording>/<frame_id>.png`, which `autolabel evaluate --predictions` reads,
`RUN/model.pt` (the weights, for `load_model`) and `RUN/training.json`: the settings, seed,
class weights, every epoch's losses and scores, the held-out scores against the labels and the
wall and CPU time.

The default network (`--model small`) is a small encoder-decoder of dilated convolutions with
the pixel's position as two more input channels (the labels' far edge and the lens circle sit
at fixed places in the image); `--model lraspp` is torchvision's LR-ASPP MobileNetV3-Large,
built with random weights (nothing is downloaded). Runs are deterministic for a seed and a
thread count (`--threads`).
"""

from __future__ import annotations

import argparse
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

from autolabel.atomic import atomic_path
from autolabel.dataset import write_png

IGNORE = 255
CLASSES = ("background", "crop", "lane")


def _block(cin: int, cout: int, stride: int = 1, dilation: int = 1) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, stride, padding=dilation, dilation=dilation, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


class SmallSegNet(nn.Module):
    """Encoder to 1/4 size, dilated context (1, 2, 4, 8), decoder with a 1/2-size skip."""

    def __init__(self, width: int = 32, classes: int = 3, coords: bool = True) -> None:
        super().__init__()
        self.coords = coords
        self.enc1 = _block(5 if coords else 3, width // 2, stride=2)
        self.enc2 = _block(width // 2, width, stride=2)
        self.context = nn.Sequential(*(_block(width, width, dilation=d) for d in (1, 2, 4, 8)))
        self.dec = _block(width + width // 2, width // 2)
        self.head = nn.Conv2d(width // 2, classes, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Return the logits (N, 3, h, w) of images (N, 3, h, w), centred on 0."""
        n, _, h, w = x.shape
        ys = torch.linspace(-1, 1, h, dtype=x.dtype).view(1, 1, h, 1).expand(n, 1, h, w)
        xs = torch.linspace(-1, 1, w, dtype=x.dtype).view(1, 1, 1, w).expand(n, 1, h, w)
        e1 = self.enc1(torch.cat([x, xs, ys], 1) if self.coords else x)
        c = self.context(self.enc2(e1))
        up = F.interpolate(c, size=e1.shape[2:], mode="bilinear", align_corners=False)
        d = self.dec(torch.cat([up, e1], 1))
        return F.interpolate(self.head(d), size=(h, w), mode="bilinear", align_corners=False)


class LRASPP(nn.Module):
    """torchvision's LR-ASPP MobileNetV3-Large with random weights, logits only."""

    def __init__(self, classes: int = 3) -> None:
        super().__init__()
        from torchvision.models.segmentation import lraspp_mobilenet_v3_large

        self.net = lraspp_mobilenet_v3_large(
            weights=None, weights_backbone=None, num_classes=classes
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Return the logits (N, 3, h, w)."""
        return self.net(x)["out"]  # type: ignore[no-any-return]


MEAN = torch.tensor([0.5, 0.5, 0.5]).view(1, 3, 1, 1)


def class_weights(masks: torch.Tensor) -> torch.Tensor:
    """Return per-class loss weights: 1/sqrt(share of the labelled train pixels), mean 1."""
    counts = torch.bincount(masks[masks != IGNORE].flatten(), minlength=3)[:3].double()
    share = counts / counts.sum().clamp(min=1)
    weights = torch.where(share > 0, share.clamp(min=1e-4).rsqrt(), torch.zeros_like(share))
    return (weights / weights[weights > 0].mean()).float()


def confusion(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Return the 3x3 confusion matrix (rows: label, columns: prediction), 255 not counted."""
    keep = target != IGNORE
    index = target[keep] * 3 + pred[keep]
    return torch.bincount(index, minlength=9).view(3, 3)


def iou(matrix: torch.Tensor) -> list[float]:
    """Return each class's IoU of a confusion matrix (NaN where a class is absent)."""
    m = matrix.double()
    tp = m.diag()
    union = m.sum(0) + m.sum(1) - tp
    return [
        float(v) if u > 0 else float("nan")
        for v, u in zip(tp / union.clamp(min=1), union, strict=True)
    ]


def augment(
    images: torch.Tensor, masks: torch.Tensor, g: torch.Generator
) -> tuple[torch.Tensor, torch.Tensor]:
    """Mirror half the batch left-right and jitter brightness and contrast (seeded)."""
    flip = torch.rand(len(images), generator=g) < 0.5
    images = torch.where(flip.view(-1, 1, 1, 1), images.flip(3), images)
    masks = torch.where(flip.view(-1, 1, 1), masks.flip(2), masks)
    gain = 1 + 0.4 * (torch.rand(len(images), 1, 1, 1, generator=g) - 0.5)
    bias = 0.1 * (torch.rand(len(images), 1, 1, 1, generator=g) - 0.5)
    mean = images.mean(dim=(1, 2, 3), keepdim=True)
    return ((images - mean) * gain + mean + bias).clamp(0, 1), masks


def predict(model: nn.Module, images: torch.Tensor, batch: int = 16) -> torch.Tensor:
    """Return the logits (N, 3, h, w) of images in [0, 1]."""
    with torch.no_grad():
        return torch.cat([model(chunk - MEAN) for chunk in images.split(batch)])


def write_predictions(model: nn.Module, split: Split, out: Path) -> list[float]:
    """Write each sample's predicted mask at its stored size; return IoU against its labels."""
    images, matrix = split.image_tensor(), torch.zeros(3, 3, dtype=torch.int64)
    for i, logits in enumerate(predict(model, images)):
        matrix += confusion(logits.argmax(0), torch.from_numpy(split.masks[i].astype(np.int64)))
        w, h = split.sizes[i]
        full = F.interpolate(logits[None], size=(h, w), mode="bilinear", align_corners=False)
        mask = full[0].argmax(0).to(torch.uint8).numpy()
        write_png(out / split.recordings[i] / f"{split.ids[i]}.png", mask)
    return iou(matrix)


def load_model(path: Path) -> nn.Module:
    """Return the network a run saved in `path` (RUN/model.pt), in eval mode."""
    saved = torch.load(path, weights_only=True)
    small = saved["model"] == "small"
    model = SmallSegNet(saved["width"], coords=saved.get("coords", True)) if small else LRASPP()
    model.load_state_dict(saved["state"])
    return model.eval()


def main(argv: list[str] | None) -> None:
    """Parse the command line, train, write the predictions and training.json."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("dataset", type=Path, help="dataset folder or its Hugging Face export")
    p.add_argument("-o", "--output", type=Path, required=True, help="the run folder")
    p.add_argument("--epochs", type=int, default=80, help="most epochs [80]")
    p.add_argument("--size", default="160x120", help="training size WxH [160x120]")
    p.add_argument("--seed", type=int, default=0, help="seed of every draw [0]")
    p.add_argument("--model", choices=("small", "lraspp"), default="small")
    p.add_argument("--width", type=int, default=32, help="channels of --model small [32]")
    p.add_argument("--no-coords", action="store_true", help="no position channels (small)")
    p.add_argument("--batch", type=int, default=8, help="batch size [8]")
    p.add_argument("--lr", type=float, default=3e-3, help="peak learning rate [0.003]")
    p.add_argument("--patience", type=int, default=20, help="epochs without a better val [20]")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads [torch's]")
    p.add_argument("--no-class-weights", action="store_true", help="unweighted cross entropy")
    p.add_argument("-q", "--quiet", action="store_true", help="no per-epoch lines")
    a = p.parse_args(argv)
    if a.epochs < 1 or a.batch < 1 or a.patience < 1:
        raise TrainError("--epochs, --batch and --patience must be at least 1")
    size = parse_size(a.size)
    log = (lambda s: None) if a.quiet else print
    seed_everything(a.seed, a.threads)
    wall0, cpu0 = clock()
    splits = load_splits(a.dataset, "frames", size, masks=True)
    train, val = splits["train"], splits["val"]
    held_name = "test" if splits["test"] else "val"
    x_train, y_train = train.image_tensor(), train.mask_tensor()
    x_val, y_val = val.image_tensor(), val.mask_tensor()
    weights = torch.ones(3) if a.no_class_weights else class_weights(y_train)
    model = SmallSegNet(a.width, coords=not a.no_coords) if a.model == "small" else LRASPP()
    g = torch.Generator().manual_seed(a.seed)

    def step(idx: torch.Tensor) -> torch.Tensor:
        images, masks = augment(x_train[idx], y_train[idx], g)
        return F.cross_entropy(model(images - MEAN), masks, weight=weights, ignore_index=IGNORE)

    def evaluate() -> tuple[float, float]:
        logits = predict(model, x_val)
        loss = F.cross_entropy(logits, y_val, weight=weights, ignore_index=IGNORE)
        ious = iou(confusion(logits.argmax(1), y_val))
        return float(loss), float(np.nanmean(ious[1:]))

    wall1, cpu1 = clock()
    history = train_loop(
        model, step, evaluate, len(train), a.epochs, a.batch, a.patience, a.lr, a.seed, log
    )
    wall2, cpu2 = clock()
    held = write_predictions(model, splits[held_name], a.output / "predictions")
    wall3, cpu3 = clock()
    scores = dict(zip(CLASSES, held, strict=True))
    record = run_record(a, size, splits, model, history)
    record["settings"] |= {
        "model": a.model,
        "width": a.width,
        "coords": not a.no_coords,
        "class_weights": weights.tolist(),
        "ignore_index": IGNORE,
        "augment": "mirror, brightness/contrast",
        "loss": "cross entropy",
    }
    record |= {
        "val_miou": history.val_score,
        "predictions": {
            "split": held_name,
            "folder": "predictions",
            "frames": len(splits[held_name]),
        },
        "held_out_iou_vs_labels": {
            "split": held_name,
            "size": list(size),
            **scores,
            "miou": float(np.nanmean(held[1:])),
        },
        "time_s": {"read": wall1 - wall0, "train": wall2 - wall1, "predict": wall3 - wall2},
        "cpu_s": {"read": cpu1 - cpu0, "train": cpu2 - cpu1, "predict": cpu3 - cpu2},
    }
    with atomic_path(a.output / "model.pt") as tmp:
        saved = {"model": a.model, "width": a.width, "coords": not a.no_coords}
        torch.save({**saved, "state": model.state_dict()}, tmp)
    write_json(a.output / "training.json", record)
    print(
        f"trained {len(history.train_loss)} epochs (best {history.best_epoch}) in "
        f"{wall2 - wall1:.0f} s ({cpu2 - cpu1:.0f} CPU-s); {held_name} IoU against the labels: "
        f"crop {scores['crop']:.3f}, lane {scores['lane']:.3f}; predictions in "
        f"{a.output / 'predictions'}"
    )


if __name__ == "__main__":
    run_main(main)
