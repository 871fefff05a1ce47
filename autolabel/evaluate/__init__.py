"""Evaluate labels against hand labels, and networks against labels (Paper III's tables).

`evaluate_dataset` scores a dataset's masks (or a network's predictions) against a reference
and writes a report; `metrics` holds the confusion-matrix metrics, `labels` and `formats/` read
hand labels, `pose` reads the row pose from a mask, `views` scores predicted view angles.
"""
