"""The dataset folder: atomic files and PNG, Parquet tables and the dataset.json manifest."""

from autolabel.atomic import atomic_path, remove_temporaries, write_bytes
from autolabel.dataset.files import (
    read_png,
    read_table,
    sha256_of,
    write_json,
    write_png,
    write_table,
)
from autolabel.dataset.manifest import MANIFEST, Dataset, describe_changes
from autolabel.dataset.paths import read_resolved, resolve_paths
from autolabel.dataset.tables import (
    FRAMES,
    GNSS,
    VIEW_COLUMNS,
    VIEW_TYPES,
    VIEWS,
    FramePoses,
    float_column,
    replace_columns,
)
from autolabel.png import encode_png

__all__ = [
    "FRAMES",
    "GNSS",
    "MANIFEST",
    "VIEWS",
    "VIEW_COLUMNS",
    "VIEW_TYPES",
    "Dataset",
    "FramePoses",
    "atomic_path",
    "describe_changes",
    "encode_png",
    "float_column",
    "read_png",
    "read_resolved",
    "read_table",
    "remove_temporaries",
    "replace_columns",
    "resolve_paths",
    "sha256_of",
    "write_bytes",
    "write_json",
    "write_png",
    "write_table",
]
