"""The glove description (fibers, hub tunnels, markers, placement): one versioned data file."""

from fiberhand.glove.description import (
    DIGITS,
    HUB_BORE_LENGTH_MM,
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
    "HUB_BORE_LENGTH_MM",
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
