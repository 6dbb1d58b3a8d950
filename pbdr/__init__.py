"""The `pbdr` command line: the top layer, over `analysis/`, `diagrams/` and `systems/`."""
