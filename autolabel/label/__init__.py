"""Labels in the image: ground projection of every pixel, and virtual pinhole views."""
