"""The glove description (fibers, hub tunnels, markers, placement): one versioned data file."""

from fiberhand.glove.description import (
    DIGITS,
    FiberSpec,
    Glove,
    GloveFormatError,
    HubPlacement,
    HubSpec,
    TunnelSpec,
    load_glove,
    mirror_glove,
    parse_glove,
)

__all__ = [
    "DIGITS",
    "FiberSpec",
    "Glove",
    "GloveFormatError",
    "HubPlacement",
    "HubSpec",
    "TunnelSpec",
    "load_glove",
    "mirror_glove",
    "parse_glove",
]
