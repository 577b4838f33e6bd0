"""YAML presets, one folder per config family."""
