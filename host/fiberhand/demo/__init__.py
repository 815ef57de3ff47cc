"""The demos behind ``fiberhand demo``: synthetic motion through the reference pipeline.

Part 1 (``pipeline.py``): routed fibers -> forward model + noise -> shape
reconstruction -> registration, compared with the routed truth.
"""

from fiberhand.demo.pipeline import (
    DEFAULT_FRAMES,
    DEFAULT_NOISE_PM,
    DEFAULT_SEED,
    FLEXED_DEG,
    RATE_HZ,
    DemoResult,
    flexed_pose,
    format_table,
    initial_n1,
    motion,
    run_demo,
)

__all__ = [
    "DEFAULT_FRAMES", "DEFAULT_NOISE_PM", "DEFAULT_SEED", "FLEXED_DEG", "RATE_HZ", "DemoResult",
    "flexed_pose", "format_table", "initial_n1", "motion", "run_demo",
]
