"""Sub-task segmentation rules, one registered segmenter per task; pure functions."""
