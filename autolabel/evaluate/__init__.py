"""Evaluate labels against hand labels, and networks against labels (Paper III's tables).

`evaluate_dataset` scores a dataset's masks (or a network's predictions) against a reference
and writes a report (`run`, with `compare`: what is scored against what, `tally`: the sums,
`report`: the files); `metrics` holds the confusion-matrix and boundary metrics; `labels` and
`formats/` read hand labels; `pose` reads the row pose from a mask (`geometry`: with the
dataset's own project geometry); `views` scores predicted view angles and classes.
"""

from autolabel.evaluate.labels import Classes, LabelSet, open_labels
from autolabel.evaluate.pose import PoseFit, PoseFitter, Search
from autolabel.evaluate.run import evaluate_dataset

__all__ = [
    "Classes",
    "LabelSet",
    "PoseFit",
    "PoseFitter",
    "Search",
    "evaluate_dataset",
    "open_labels",
]
