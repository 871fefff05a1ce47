"""The field map: surveyed rows, crop and lane polygons, row-relative poses, ground labellers."""
