"""What the training examples share: reading a split dataset, seeding, the epoch loop.

Not a module of autolabel (torch is not one of its dependencies): `train_segmentation.py` and
`train_heading.py` import it from beside them. Install what they need with
`pip install -e '.[train]'` (torch and torchvision, CPU is enough).

A dataset is either an autolabel dataset folder (`frames.parquet` or `views.parquet` with the
`split` column of `autolabel split`) or its Hugging Face export (`autolabel export --format hf`:
`export.json` and `data/<split>-<n>.parquet` with the images and masks embedded). Samples are
decoded once, resized to the training size and kept in memory: a few hundred frames at
320x240 are tens of MB.
"""

from __future__ import annotations

import json
import os
import platform
import random
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pyarrow.parquet as pq
import torch

from autolabel.atomic import write_bytes

SPLITS = ("train", "val", "test")
HF_SPLITS = {"validation": "val"}  # the Hub's name of our val split


class TrainError(Exception):
    """A user's mistake in the input (the scripts print it as one line and exit 2)."""


@dataclass
class Split:
    """The samples of one split, decoded at the training size."""

    ids: list[str] = field(default_factory=list)  # frame_id or view_id
    recordings: list[str] = field(default_factory=list)
    sizes: list[tuple[int, int]] = field(default_factory=list)  # (width, height) as stored
    images: list[np.ndarray] = field(default_factory=list)  # (h, w, 3) uint8 RGB
    masks: list[np.ndarray] = field(default_factory=list)  # (h, w) uint8 ids, or empty
    rows: list[dict[str, Any]] = field(default_factory=list)  # the table's other columns

    def __len__(self) -> int:
        return len(self.ids)

    def image_tensor(self) -> torch.Tensor:
        """Return the images as one float tensor (N, 3, h, w) in [0, 1]."""
        stack = np.stack(self.images).transpose(0, 3, 1, 2)
        return torch.from_numpy(np.ascontiguousarray(stack)).float() / 255.0

    def mask_tensor(self) -> torch.Tensor:
        """Return the masks as one int64 tensor (N, h, w)."""
        return torch.from_numpy(np.stack(self.masks).astype(np.int64))


def parse_size(text: str) -> tuple[int, int]:
    """Parse 'WxH' into (width, height)."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise TrainError(f"--size {text!r}: give WIDTHxHEIGHT, e.g. 160x120") from None
    if w < 16 or h < 16:
        raise TrainError(f"--size {text!r}: at least 16x16")
    return w, h


def seed_everything(seed: int, threads: int | None) -> None:
    """Seed every generator and make torch's CPU kernels deterministic."""
    random.seed(seed)
    torch.manual_seed(seed)
    torch.use_deterministic_algorithms(True)
    if threads:
        torch.set_num_threads(threads)


def _decode(data: bytes, flags: int, what: str) -> np.ndarray:
    array = cv2.imdecode(np.frombuffer(data, np.uint8), flags)
    if array is None:
        raise TrainError(f"{what}: not a readable image")
    return array


def _resize(image: np.ndarray, size: tuple[int, int], nearest: bool) -> np.ndarray:
    mode = cv2.INTER_NEAREST if nearest else cv2.INTER_AREA
    return cv2.resize(image, size, interpolation=mode)


def _rows_of_folder(
    root: Path, table: str
) -> list[tuple[str, dict[str, Any], bytes, bytes | None]]:
    path = root / f"{table}.parquet"
    if not path.is_file():
        hint = "autolabel views" if table == "views" else "autolabel extract"
        raise TrainError(f"{path}: not found; give a dataset folder ({hint} writes it)")
    rows = pq.read_table(path).to_pylist()
    if not rows or "split" not in rows[0]:
        raise TrainError(f"{path}: has no split column; run 'autolabel split {root}' first")
    out = []
    for row in rows:
        if row["split"] is None or (table == "frames" and row.get("mask_path") is None):
            continue
        image = (root / row["image_path"]).read_bytes()
        mask = (root / row["mask_path"]).read_bytes() if row.get("mask_path") else None
        out.append((row["split"], row, image, mask))
    return out


def _rows_of_export(root: Path) -> list[tuple[str, dict[str, Any], bytes, bytes | None]]:
    out = []
    for shard in sorted((root / "data").glob("*.parquet")):
        split = shard.name.rsplit("-", 1)[0]
        split = HF_SPLITS.get(split, split)
        for row in pq.read_table(shard).to_pylist():
            image, mask = row.pop("image"), row.pop("mask")
            out.append((split, row, image["bytes"], mask["bytes"] if mask else None))
    return out


def load_splits(
    root: str | Path,
    table: str,
    size: tuple[int, int],
    masks: bool,
    advance: Callable[[], None] | None = None,
) -> dict[str, Split]:
    """Read every split sample of `table` (frames or views) at `size` (width, height).

    Args:
        root: A dataset folder, or the folder of its Hugging Face export.
        table: `frames` or `views`.
        size: The training size; images are area-averaged, masks nearest-sampled.
        masks: Decode the masks too (segmentation); samples without one are skipped.
        advance: Called once per sample read.
    """
    root = Path(root)
    if (root / "export.json").is_file():
        exported = json.loads((root / "export.json").read_text()).get("table")
        if exported != table:
            raise TrainError(f"{root}: an export of the {exported} table; export --table {table}")
        rows = _rows_of_export(root)
    elif root.is_dir():
        rows = _rows_of_folder(root, table)
    else:
        raise TrainError(f"{root}: not a dataset folder or an autolabel export")
    splits = {name: Split() for name in SPLITS}
    for split, row, image_bytes, mask_bytes in rows:
        if masks and mask_bytes is None:
            continue
        key = row.get("view_id") if table == "views" else row.get("frame_id")
        bgr = _decode(image_bytes, cv2.IMREAD_COLOR, f"{root}: {key}")
        s = splits[split]
        s.ids.append(str(key))
        s.recordings.append(str(row.get("recording")))
        s.sizes.append((bgr.shape[1], bgr.shape[0]))
        s.images.append(cv2.cvtColor(_resize(bgr, size, nearest=False), cv2.COLOR_BGR2RGB))
        if masks and mask_bytes is not None:
            mask = _decode(mask_bytes, cv2.IMREAD_UNCHANGED, f"{root}: mask of {key}")
            s.masks.append(_resize(mask, size, nearest=True))
        s.rows.append(row)
        if advance is not None:
            advance()
    if not splits["train"]:
        raise TrainError(f"{root}: no train samples; run 'autolabel split' with a train share")
    if not splits["val"]:
        raise TrainError(
            f"{root}: no val samples for early stopping; split with a val share "
            "(autolabel split --fractions 0.7,0.15,0.15)"
        )
    return splits


@dataclass
class History:
    """What each epoch did, for training.json."""

    train_loss: list[float] = field(default_factory=list)
    val_loss: list[float] = field(default_factory=list)
    val_score: list[float] = field(default_factory=list)
    best_epoch: int = 0
    stopped_early: bool = False


def train_loop(
    model: torch.nn.Module,
    step: Callable[[torch.Tensor], torch.Tensor],
    evaluate: Callable[[], tuple[float, float]],
    n_train: int,
    epochs: int,
    batch: int,
    patience: int,
    lr: float,
    seed: int,
    log: Callable[[str], None],
) -> History:
    """Train with AdamW and a cosine schedule; keep the weights of the best val score.

    Args:
        model: The network (its best state is loaded back at the end).
        step: The loss of a batch of train indices (with augmentation, in train mode).
        evaluate: (val loss, val score) in eval mode; a higher score is better.
        n_train: Train samples.
        epochs: The most epochs.
        batch: Samples per step.
        patience: Stop after this many epochs without a better val score.
        lr: The one-cycle schedule's peak learning rate.
        seed: Seed of the order of the train samples.
        log: Called with a line per epoch.
    """
    optimiser = torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=1e-4)
    steps = epochs * max(1, -(-n_train // batch))
    schedule = torch.optim.lr_scheduler.OneCycleLR(optimiser, max_lr=lr, total_steps=steps)
    order = torch.Generator().manual_seed(seed)
    history, best, best_state = History(), -np.inf, None
    for epoch in range(epochs):
        model.train()
        total, seen = 0.0, 0
        for idx in torch.randperm(n_train, generator=order).split(batch):
            loss = step(idx)
            optimiser.zero_grad(set_to_none=True)
            loss.backward()
            optimiser.step()
            schedule.step()
            total += float(loss.detach()) * len(idx)
            seen += len(idx)
        model.eval()
        with torch.no_grad():
            val_loss, score = evaluate()
        history.train_loss.append(total / seen)
        history.val_loss.append(val_loss)
        history.val_score.append(score)
        if score > best:
            best, history.best_epoch = score, epoch + 1
            best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
        log(
            f"epoch {epoch + 1}/{epochs}: train loss {total / seen:.4f}, "
            f"val loss {val_loss:.4f}, val score {score:.4f}"
        )
        if epoch + 1 - history.best_epoch >= patience:
            history.stopped_early = True
            break
    if best_state is not None:
        model.load_state_dict(best_state)
    model.eval()
    return history


def run_record(
    a: Any, size: tuple[int, int], splits: dict[str, Split], model: torch.nn.Module, h: History
) -> dict[str, Any]:
    """Return what every training.json holds: the input, the shared settings, the epochs."""
    return {
        "dataset": str(Path(a.dataset).resolve()),
        "settings": {
            "size": list(size),
            "epochs": a.epochs,
            "batch": a.batch,
            "lr": a.lr,
            "patience": a.patience,
            "seed": a.seed,
            "threads": torch.get_num_threads(),
            "optimiser": "AdamW, one-cycle",
        },
        "samples": {name: len(s) for name, s in splits.items()},
        "parameters": sum(p.numel() for p in model.parameters()),
        "epochs_run": len(h.train_loss),
        "best_epoch": h.best_epoch,
        "stopped_early": h.stopped_early,
        "train_loss": h.train_loss,
        "val_loss": h.val_loss,
        "torch": torch.__version__,
        "machine": platform.platform(),
    }


def cpu_seconds() -> float:
    """Return this process's CPU time (user + system), s."""
    t = os.times()
    return t.user + t.system


def _finite(obj: Any) -> Any:
    if isinstance(obj, float):
        return obj if np.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v) for v in obj]
    return obj


def write_json(path: Path, obj: Any) -> None:
    """Write JSON atomically (NaN as null)."""
    write_bytes(path, (json.dumps(_finite(obj), indent=2, allow_nan=False) + "\n").encode())


def run_main(main: Callable[[list[str] | None], None]) -> None:
    """Run a script's main; a TrainError is one line on stderr and exit 2."""
    try:
        main(None)
    except TrainError as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)


def clock() -> tuple[float, float]:
    """Return (wall s, CPU s) now."""
    return time.perf_counter(), cpu_seconds()
