"""The extract stage: recordings in, frames with synchronised base poses out."""
