"""WebDataset tar shards, for streaming training on a cluster.

`<split>-<n>.tar`; each sample is `<key>.image.jpg|png`, `<key>.mask.png` and `<key>.json`
(every other column and the split).
"""

from __future__ import annotations

import io
import json
import tarfile
from collections.abc import Callable, Iterable
from pathlib import Path

from autolabel.atomic import atomic_path
from autolabel.export.samples import Sample, shards

PAX = tarfile.PAX_FORMAT


def sample_files(sample: Sample) -> list[tuple[str, bytes]]:
    """Return the tar members of one sample: name and bytes."""
    meta = {**sample.columns, "split": sample.split}
    files = [(f"{sample.key}.image.{sample.image_ext}", sample.image)]
    if sample.mask is not None:
        files.append((f"{sample.key}.mask.png", sample.mask))
    files.append((f"{sample.key}.json", json.dumps(meta, default=str).encode()))
    return files


def write_webdataset(
    split: str,
    samples: Iterable[Sample],
    out: Path,
    shard_bytes: int,
    advance: Callable[[int], None],
) -> list[str]:
    """Write one split's samples as tar shards of about `shard_bytes` each; return their names."""
    names: list[str] = []
    for shard in shards(samples, shard_bytes):
        name = f"{split}-{len(names):06d}.tar"
        with (
            atomic_path(out / name) as tmp,
            tarfile.open(tmp, "w", format=tarfile.PAX_FORMAT) as tar,
        ):
            for sample in shard:
                for member, data in sample_files(sample):
                    info = tarfile.TarInfo(member)
                    info.size, info.mode = len(data), 0o644
                    tar.addfile(info, io.BytesIO(data))
                advance(1)
        names.append(name)
    return names
