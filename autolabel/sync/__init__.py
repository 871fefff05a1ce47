"""The GNSS track of a recording, and base poses interpolated at frame stamps."""
