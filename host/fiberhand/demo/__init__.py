"""`fiberhand demo`: a simulated dataset from the factory station to the device.

See ``pipeline.py`` (the stages), ``factory.py`` (the station and the
``calibration`` section), ``device_link.py`` (the device) and ``plots.py``
(the figures).
"""

from fiberhand.demo.factory import DemoStageError
from fiberhand.demo.pipeline import DemoConfig, DemoResult, run_demo

__all__ = ["DemoConfig", "DemoResult", "DemoStageError", "run_demo"]
