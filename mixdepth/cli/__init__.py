"""Every entry point: thin Hydra / argparse commands and the task functions they run. Nothing in the package imports
this layer (docs/architecture.md)."""
