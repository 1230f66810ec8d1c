"""The demo main job (``asanet demo``): learning depth, ego-motion and moving-object masks from
synthetic video in about ten minutes on a CPU, with a report beside the untrained networks."""

from .run import DemoOptions, run_demo

__all__ = ["DemoOptions", "run_demo"]
