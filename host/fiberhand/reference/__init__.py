"""The float reference over recorded sessions (shape -> registration -> self-calibration -> IK).

See ``session.py``; the per-frame algorithms are in `fiberhand.shape`,
`fiberhand.registration` and `fiberhand.ik`.
"""

from fiberhand.reference.session import (
    SELFCAL_FRAMES,
    PosedSession,
    RegisteredSession,
    calibrate_placement,
    register_session,
    solve_session,
)

__all__ = [
    "SELFCAL_FRAMES", "PosedSession", "RegisteredSession", "calibrate_placement",
    "register_session", "solve_session",
]
