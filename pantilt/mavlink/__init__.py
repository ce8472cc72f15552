"""The rig as a MAVLink Gimbal Protocol v2 gimbal (manager and device in one component), for ground stations,
autopilots and MAVSDK: :class:`GimbalEndpoint` runs around a connected
:class:`~pantilt.controller.PanTiltController`::

    from pantilt.controller import PanTiltController
    from pantilt.mavlink import GimbalEndpoint

    with PanTiltController.simulated() as rig:
        rig.connect()
        with GimbalEndpoint(rig, connection="udpout:127.0.0.1:14550") as gimbal:
            gimbal.run_for(60.0)
        print(gimbal.stats.summary())

Rooms: :mod:`~pantilt.mavlink.frames` (FRD ↔ FLU, the one place), :mod:`~pantilt.mavlink.protocol` (pymavlink
loaded with MAVLink 2, flags, arbitration, capability and failure flags, the counts), :mod:`~pantilt.mavlink.earth`
(the vehicle's attitude and the earth-frame lock), :mod:`~pantilt.mavlink.setpoints` (a MAVLink setpoint as a
controller setpoint), :mod:`~pantilt.mavlink.endpoint` (messages in and out, checks, commands, timers on the
controller's clock). pymavlink is an optional dependency: ``pip install 'pantilt[mavlink]'``.
"""

from __future__ import annotations

from pantilt.mavlink.endpoint import GimbalEndpoint
from pantilt.mavlink.protocol import Arbiter, EndpointStats, load_mavutil

__all__ = ["Arbiter", "EndpointStats", "GimbalEndpoint", "load_mavutil"]
