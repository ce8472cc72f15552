"""The camera's image: its intrinsics (pixels ↔ rays), detections (what a detector saw in a frame) and the tracker
that follows them on the live loop.

- :mod:`pantilt.vision.intrinsics`: :class:`Intrinsics` (OpenCV's pinhole + plumb-bob model, own undistortion),
  :func:`read_calibration_yaml` (the ROS / OpenCV calibration file);
- :mod:`pantilt.vision.detection`: :class:`Detection` and its stream-line forms (``pixel``, ``bbox``, ``lost``);
- :mod:`pantilt.vision.tracker`: :class:`Tracker`, the constant-velocity filter in world direction space whose
  prediction the loop follows (``set_path``), with the lost / hold / on_lost logic.

Nothing here imports the controller or the CLI (they import this); no OpenCV at run time.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from pantilt.vision.detection import Detection, parse_detection
from pantilt.vision.intrinsics import Intrinsics, read_calibration_yaml

if TYPE_CHECKING:
    from pantilt.vision.tracker import Tracker

__all__ = ["Detection", "Intrinsics", "Tracker", "parse_detection", "read_calibration_yaml"]


def __getattr__(name: str) -> Any:
    # The tracker builds targets (pantilt.targets imports the detections from here): imported when asked for.
    if name == "Tracker":
        from pantilt.vision.tracker import Tracker

        return Tracker
    raise AttributeError(f"module 'pantilt.vision' has no attribute {name!r}")
