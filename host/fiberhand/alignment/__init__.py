"""Factory tunnel alignment: the rigid correction of the hub tunnels from a mocap session."""

from fiberhand.alignment.tunnel import (
    AlignmentFrame,
    TunnelAlignment,
    estimate_tunnel_alignment,
)

__all__ = ["AlignmentFrame", "TunnelAlignment", "estimate_tunnel_alignment"]
