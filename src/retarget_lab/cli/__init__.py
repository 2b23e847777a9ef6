"""Every entry point: the Hydra app and the argparse commands, thin over the packages above."""
