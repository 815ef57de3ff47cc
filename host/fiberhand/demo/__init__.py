"""`fiberhand demo`: a simulated dataset through the float reference, with tunnel alignment.

See ``pipeline.py`` (the stages) and ``plots.py`` (the figures).
"""

from fiberhand.demo.pipeline import DemoConfig, DemoResult, run_demo

__all__ = ["DemoConfig", "DemoResult", "run_demo"]
