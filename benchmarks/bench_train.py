"""Close the loop (Paper III, Tables II and III): train on the labels, score against the truth.

On a demo drive long enough to split by section, with the truth of its scene, this makes the
label variants that exist (strips, the default; `--boundary image` where `autolabel project`
has it; the strips with a 3 px ignore band; the far field ignored (`--far-field ignore`, where
`autolabel project` has it); the strips learnt by the network without its
position channels, `--no-coords`; and the scene's true masks, as a network trained on hand
labels would be), splits each the same way (`--by section`, the
guard 2.5 m: frames of different splits are at least the labelled extent, 5 m, apart, and the
demo drives its row one way, so no test ground was labelled in a train frame), trains
`examples/train_segmentation.py` on each, and scores on the held-out (test) section:

- the labels' own IoU against the truth (Table I on those frames),
- the network's IoU against the truth (Table II: does it beat its labels?),
- the row pose read from the predicted masks against GNSS (Table III: heading, lateral MAE),
  beside the pose read from the true masks (the floor: the GNSS noise itself).

Then the strip-trained network is run on the real strawberry frame with its hand label
(`../shared/data/sintef/straight.png`, rectilinear, where the demo's camera is a fisheye):
does anything carry over?

    python benchmarks/bench_train.py [--frames 400] [--demo-size 320x240] [--scene realistic]
        [--size 160x120] [--epochs 80] [--threads 1] [--section-length 10] [--guard 2.5]
        [--out DIR] [--variants strips,boundary,band,farfield,nocoords,truth]

The realistic demo took 0.36 CPU-s a frame at 320x240 (4.2 at 640x480), every stage included.

Every step runs in its own process, one thread, and its CPU time is reported with the load.
"""

import argparse
import json
import os
import platform
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SINTEF = ROOT.parent / "shared" / "data" / "sintef"
STEPS: list[dict] = []


def load() -> str:
    return "/".join(f"{v:.1f}" for v in os.getloadavg())


def child_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def run(name, *args):
    """Run a command, record its wall and CPU time and the load; fail loudly."""
    wall, cpu, before = time.perf_counter(), child_cpu(), load()
    proc = subprocess.run([str(a) for a in args], capture_output=True, text=True)
    if proc.returncode != 0:
        sys.exit(f"{name} failed:\n{' '.join(map(str, args))}\n{proc.stdout}{proc.stderr}")
    step = {
        "step": name,
        "wall_s": round(time.perf_counter() - wall, 1),
        "cpu_s": round(child_cpu() - cpu, 1),
        "load_before": before,
        "load_after": load(),
    }
    STEPS.append(step)
    print(f"  {name}: {step['wall_s']} s wall, {step['cpu_s']} CPU-s (load {before} -> {load()})")
    return proc.stdout


def has_option(command, option):
    helptext = subprocess.run(
        ["autolabel", command, "--help"], capture_output=True, text=True, check=True
    ).stdout
    return option in helptext


def truth_labels(demo, frames):
    """Return a folder of the truth of `frames` (rows of frames.parquet), as evaluate reads it."""
    out = demo / "truth_held"
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir()
    per_frame = demo / "truth" / "masks"
    for row in frames:
        png = per_frame / row["recording"] / f"{row['frame_id']}.png"
        labelme = demo / "labels" / f"{row['frame_id']}.json"
        source = png if png.is_file() else labelme
        if not source.is_file():
            sys.exit(f"{source}: no truth for {row['frame_id']}")
        shutil.copy(source, out / source.name)
    kinds = {p.suffix for p in out.iterdir()}
    return out, "png" if kinds == {".png"} else "labelme"


def held_out(dataset):
    import pyarrow.parquet as pq

    rows = pq.read_table(dataset / "frames.parquet").to_pylist()
    return [r for r in rows if r["split"] == "test"]


def copy_masks(dataset, frames, out):
    """Copy the masks of `frames` into out/<recording>/ (to read the pose from them)."""
    shutil.rmtree(out, ignore_errors=True)
    for row in frames:
        target = out / row["recording"] / Path(row["mask_path"]).name
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(dataset / row["mask_path"], target)
    return out


def claimed_iou(dataset, frames, truth_dir):
    """Return the labels' crop, lane IoU and fwIoU against the truth where they claim a class.

    `autolabel evaluate` reads a scored mask's 255 (the ignore band) as a class id, so the
    band's labels are scored here: pixels the labels mark 255 are left out.
    """
    matrix = np.zeros((3, 3), np.int64)
    for row in frames:
        label = cv2.imread(str(dataset / row["mask_path"]), cv2.IMREAD_UNCHANGED)
        truth = cv2.imread(
            str(truth_dir / row["recording"] / f"{row['frame_id']}.png"), cv2.IMREAD_UNCHANGED
        )
        keep = (label != 255) & (truth != 255)
        pairs = truth[keep].astype(np.int64) * 3 + label[keep]
        matrix += np.bincount(pairs, minlength=9).reshape(3, 3)
    tp = np.diag(matrix).astype(float)
    union = matrix.sum(0) + matrix.sum(1) - tp
    iou = tp / np.maximum(union, 1)
    truth_pixels = matrix.sum(1)
    fw = (truth_pixels[1] * iou[1] + truth_pixels[2] * iou[2]) / (truth_pixels[1] + truth_pixels[2])
    share = 1 - matrix.sum() / sum(
        int((cv2.imread(str(dataset / r["mask_path"]), cv2.IMREAD_UNCHANGED) >= 0).sum())
        for r in frames
    )
    return {"crop": iou[1], "lane": iou[2], "fwiou": fw, "pixels_left_out": share}


def evaluate(name, dataset, out, labels=None, fmt="auto", predictions=None):
    args = ["autolabel", "evaluate", dataset, "-o", out, "-j", "1", "-q", "--format", fmt]
    if labels is not None:
        args += ["--labels", labels]
    if predictions is not None:
        args += ["--predictions", predictions]
    run(name, *args)
    return json.loads((out / "report.json").read_text())


def classes(report):
    c = report["classes"]
    return {"crop": c["crop"]["iou"], "lane": c["lane"]["iou"], "fwiou": report["fwiou"]}


def pose(report):
    p = report.get("pose") or {}
    return {
        "frames": p.get("frames"),
        "heading_mae_deg": p.get("heading_mae_deg"),
        "lateral_mae_cm": None if p.get("lateral_mae_m") is None else 100 * p["lateral_mae_m"],
    }


def real_frame(run_dir, size):
    """Score the strip-trained network on the real strawberry frame's hand label."""
    if not (SINTEF / "straight.png").is_file():
        return {"note": f"{SINTEF} absent: not scored"}
    sys.path.insert(0, str(ROOT / "examples"))
    import torch
    import torch.nn.functional as F
    from train_segmentation import IGNORE, MEAN, confusion, iou, load_model

    torch.set_num_threads(1)
    model = load_model(run_dir / "model.pt")
    bgr = cv2.imread(str(SINTEF / "straight.png"), cv2.IMREAD_COLOR)
    hand = cv2.imread(str(SINTEF / "straight_hand.png"), cv2.IMREAD_UNCHANGED)
    small = cv2.cvtColor(cv2.resize(bgr, size, interpolation=cv2.INTER_AREA), cv2.COLOR_BGR2RGB)
    x = torch.from_numpy(small.transpose(2, 0, 1).copy()).float()[None] / 255.0
    with torch.no_grad():
        logits = model(x - MEAN)
    full = F.interpolate(logits, size=hand.shape, mode="bilinear", align_corners=False)
    pred = full[0].argmax(0)
    matrix = confusion(pred, torch.from_numpy(hand.astype(np.int64)))
    ious = iou(matrix)
    counts = matrix.sum(1).double()
    fw = float((counts[1] * ious[1] + counts[2] * ious[2]) / (counts[1] + counts[2]))
    scored = torch.from_numpy(hand != IGNORE)
    share = torch.bincount(pred[scored], minlength=3).double() / scored.sum()
    out = run_dir / "straight_pred.png"
    colour = np.array([[0, 0, 0], [0, 200, 0], [200, 0, 200]], np.uint8)[pred.numpy()]
    cv2.imwrite(str(out), np.hstack([bgr, colour]))
    return {
        "crop": ious[1],
        "lane": ious[2],
        "fwiou": fw,
        "predicted_share_in_scored_region": dict(
            zip(("background", "crop", "lane"), share.tolist(), strict=True)
        ),
        "picture": str(out),
        "strip_labels_for_reference": {"crop": 0.858, "lane": 0.892, "fwiou": 0.875},
    }


def picture(out, frames, variants, path):
    """Draw one held-out frame: the truth, each variant's labels and its network's masks."""
    row = frames[len(frames) // 2]
    demo = out / "demo"
    image = cv2.imread(str(demo / "dataset" / row["image_path"]), cv2.IMREAD_COLOR)
    palette = np.array([[0, 0, 0], [0, 200, 0], [200, 0, 200], [128, 128, 128]], np.uint8)

    def tile(mask_path, name):
        mask = cv2.imread(str(mask_path), cv2.IMREAD_UNCHANGED)
        tinted = cv2.addWeighted(image, 0.55, palette[np.minimum(mask, 3)], 0.45, 0)
        cv2.putText(tinted, name, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1)
        return tinted

    name = f"{row['frame_id']}.png"
    tiles = [tile(demo / "truth" / "masks" / row["recording"] / name, "truth")]
    for variant, d in variants.items():
        if variant != "nocoords":
            tiles.append(tile(d / row["mask_path"], f"labels: {variant}"))
            prediction = out / f"run_{variant}" / "predictions" / row["recording"] / name
            tiles.append(tile(prediction, f"network: {variant}"))
    tiles += [np.zeros_like(image)] * (-len(tiles) % 4)
    rows = [np.hstack(tiles[i : i + 4]) for i in range(0, len(tiles), 4)]
    cv2.imwrite(str(path), np.vstack(rows))


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--frames", type=int, default=400)
    p.add_argument("--demo-size", default="320x240", help="the demo's fisheye size")
    p.add_argument("--scene", default="realistic", help="the demo's scene, where it has --scene")
    p.add_argument("--size", default="160x120")
    p.add_argument("--epochs", type=int, default=80)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--section-length", type=float, default=10.0)
    p.add_argument("--guard", type=float, default=2.5, help="split guard, m [2.5: half the extent]")
    p.add_argument("--variants", default="strips,boundary,band,farfield,nocoords,truth")
    p.add_argument("--out", type=Path, default=None, help="keep everything here")
    a = p.parse_args()
    out = a.out or Path(tempfile.mkdtemp(prefix="bench_train-"))
    out.mkdir(parents=True, exist_ok=True)
    start, wall0 = load(), time.perf_counter()
    print(f"bench_train: {platform.node()}, {os.cpu_count()} cores, load {start}, in {out}")
    realistic = has_option("demo", "--scene")
    boundary = has_option("project", "--boundary")
    missing = []
    if not realistic:
        missing.append("autolabel demo --scene realistic (the demo's scene is the labeller's)")
    demo = out / "demo"
    args = ["autolabel", "demo", demo, "--frames", a.frames, "--size", a.demo_size, "--no-video"]
    args += ["-j", "1", "-q"] + (["--scene", a.scene] if realistic else ["--labelme"])
    run("demo", *args)
    dataset = demo / "dataset"
    fractions = "0.6,0.2,0.2"
    variants = {}
    for name in a.variants.split(","):
        if name == "boundary" and not boundary:
            missing.append("autolabel project --boundary image: the image-boundary variant")
            continue
        if name == "farfield" and not has_option("project", "--far-field"):
            missing.append("autolabel project --far-field ignore: the far-field variant")
            continue
        if name == "nocoords":  # the strips again, the network without its position channels
            variants[name] = dataset
            continue
        target = dataset if name == "strips" else out / name
        if name == "truth":  # the scene's true masks as labels: the hand-labelled network
            shutil.rmtree(target, ignore_errors=True)
            shutil.copytree(dataset, target)
            for mask in (target / "masks").rglob("*.png"):
                shutil.copy(demo / "truth" / "masks" / mask.parent.name / mask.name, mask)
        elif name != "strips":
            shutil.rmtree(target, ignore_errors=True)
            shutil.copytree(dataset, target)
            extra = {
                "boundary": ["--boundary", "image"],
                "farfield": ["--far-field", "ignore"],
            }.get(name, ["--ignore-band", "3px"])
            run(f"project {name}", "autolabel", "project", target, *extra, "--overwrite",
                "-j", "1", "-q")  # fmt: skip
        run(f"split {name}", "autolabel", "split", target, "--by", "section", "--section-length",
            a.section_length, "--fractions", fractions, "--seed", a.seed, "--overwrite", "-q",
            *([] if a.guard is None else ["--guard", a.guard]))  # fmt: skip
        variants[name] = target
    held = {name: [r["frame_id"] for r in held_out(d)] for name, d in variants.items()}
    first = next(iter(held.values()))
    assert all(h == first for h in held.values()), "the variants' test splits differ"
    frames = held_out(dataset)
    truth, fmt = truth_labels(demo, frames)
    results = {}
    truth_masks = demo / "truth" / "masks" / frames[0]["recording"]
    if truth_masks.is_dir():
        floor = out / "truth_pred"
        shutil.rmtree(floor, ignore_errors=True)
        for row in frames:
            (floor / row["recording"]).mkdir(parents=True, exist_ok=True)
            shutil.copy(truth_masks / f"{row['frame_id']}.png", floor / row["recording"])
        report = evaluate("pose of truth", dataset, out / "eval_truth", predictions=floor)
        results["truth masks"] = {"pose": pose(report)}
    for name, d in variants.items():
        run_dir = out / f"run_{name}"
        extra = ["--no-coords"] if name == "nocoords" else []
        run(f"train {name}", sys.executable, ROOT / "examples" / "train_segmentation.py", d,
            "-o", run_dir, "--size", a.size, "--epochs", a.epochs, "--seed", a.seed,
            "--threads", a.threads, "-q", *extra)  # fmt: skip
        training = json.loads((run_dir / "training.json").read_text())
        net = evaluate(f"evaluate {name}", d, run_dir / "eval", truth, fmt, run_dir / "predictions")
        labels_pose = None  # the band's 255 is no predicted class: its labels' pose is the strips'
        if name not in ("band", "farfield", "nocoords", "truth"):
            labels_pose = evaluate(
                f"pose of labels {name}", d, run_dir / "eval_labels",
                predictions=copy_masks(d, frames, run_dir / "label_masks"),
            )  # fmt: skip
        auto = net["auto_labels"]
        claimed = None
        if truth_masks.is_dir():
            claimed = claimed_iou(d, frames, truth_masks.parent)
        results[name] = {
            "frames": {k: v for k, v in training["samples"].items()},
            "held_out_frames": net["frames"],
            "labels_vs_truth": {
                "crop": auto["classes"]["crop"]["iou"],
                "lane": auto["classes"]["lane"]["iou"],
                "fwiou": auto["fwiou"],
            },
            "labels_vs_truth_where_they_claim_a_class": claimed,
            "network_vs_truth": classes(net),
            "network_vs_labels_at_training_size": training["held_out_iou_vs_labels"],
            "pose_from_network": pose(net),
            "pose_from_labels": None if labels_pose is None else pose(labels_pose),
            "training": {
                "epochs_run": training["epochs_run"],
                "best_epoch": training["best_epoch"],
                "train_cpu_s": training["cpu_s"]["train"],
            },
        }
    if "strips" in variants:
        size = tuple(int(v) for v in a.size.split("x"))
        results["real strawberry frame (strip-trained network)"] = real_frame(
            out / "run_strips", size
        )
    if (demo / "truth" / "masks").is_dir():
        picture(out, frames, variants, out / "training.png")
    summary = {
        "command": " ".join(sys.argv),
        "date_utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime()),
        "machine": f"{platform.platform()}, {os.cpu_count()} cores",
        "load_start": start,
        "load_end": load(),
        "wall_min": round((time.perf_counter() - wall0) / 60, 1),
        "cpu_min": round(child_cpu() / 60, 1),
        "scene": a.scene if realistic else "the demo's own (the labeller's model)",
        "missing": missing,
        "results": results,
        "steps": STEPS,
    }
    (out / "bench_train.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps({k: v for k, v in summary.items() if k != "steps"}, indent=2))


if __name__ == "__main__":
    main()
