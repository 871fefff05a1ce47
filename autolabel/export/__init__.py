"""Exports of a dataset for training and viewing: Hugging Face Parquet, WebDataset tars, MCAP."""

from autolabel.export.run import FORMATS, ExportResult, export_dataset

__all__ = ["FORMATS", "ExportResult", "export_dataset"]
