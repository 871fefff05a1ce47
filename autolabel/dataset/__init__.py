"""The dataset folder: atomic files and PNG, Parquet tables and the dataset.json manifest."""
