"""The pipeline's stages over a dataset folder: extract, fieldmap, project, views, preview."""
