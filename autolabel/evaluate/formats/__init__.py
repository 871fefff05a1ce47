"""One module per hand-label format: PNG index masks, Labelme, CVAT masks, COCO."""
