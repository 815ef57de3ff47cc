"""Pose frames on CAN-FD (issue 6 §4): the DBC layout, the codec and the bridge. See README.md.

`layout` (the messages; writes proto/can/fiberhand.dbc), `codec`
(`PoseEncoder` PoseFrame -> can.Message, `PoseDecoder` can.Message ->
`CanPose` with counter and CRC checks), `bridge` (`publish`, `open_bus`),
`commands` (``fiberhand can-bridge`` / ``can-monitor``). Nothing is imported
here, so ``python -m fiberhand.canbridge.layout`` runs the module cleanly.
"""
