"""A synthetic camera for dry runs: an object moving in the world, seen through the rig's orientation at each
capture instant, delivered late — what ``pantilt sim`` (and ``play``) scripts follow with a ``"follow"`` step.

- :class:`ObjectPath`: the object's world positions (metres; or directions) at times (seconds from the step's
  start), linearly interpolated between them, held after the last;
- :class:`SyntheticCamera`: ``fps`` frames a second; each frame projects the object through the camera's pose at
  its capture instant (:meth:`~pantilt.vision.intrinsics.Intrinsics.pixel`, distortion included), adds Gaussian
  ``noise_px``, drops the frame with probability ``dropout`` or when the object is outside the image (or behind
  the camera), and delivers it ``latency_s`` later with its capture time — a :class:`~pantilt.vision.Detection`.

Deterministic: the noise and the dropouts come from ``random.Random(seed)``.
"""

from __future__ import annotations

import bisect
import math
import random
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

from pantilt.errors import InputError
from pantilt.vision.detection import Detection

if TYPE_CHECKING:
    from pantilt.kinematics import PanTiltGeometry
    from pantilt.vision.intrinsics import Intrinsics
    from pantilt.vision.tracker import PoseLike

__all__ = ["ObjectPath", "SyntheticCamera"]

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class ObjectPath:
    """The object's ``kind`` (``"point"``: world positions in metres; ``"dir"``: world directions, far away) at
    ``times`` (seconds, increasing, from 0) — linear between them, held after the last."""

    kind: Literal["point", "dir"]
    times: tuple[float, ...]
    positions: tuple[Vec3, ...]

    def __post_init__(self) -> None:
        if len(self.times) != len(self.positions) or not self.times:
            raise InputError("an object path needs as many times as positions, at least one")
        if any(b <= a for a, b in zip(self.times, self.times[1:], strict=False)):
            raise InputError("the object path's times must increase")
        if self.kind == "dir" and any(math.hypot(*p) < 1e-12 for p in self.positions):
            raise InputError("an object's direction cannot be a zero vector")

    @property
    def duration_s(self) -> float:
        """Seconds from the first sample to the last."""
        return self.times[-1] - self.times[0]

    def at(self, t: float) -> Vec3:
        """Where the object is ``t`` seconds after the start (a direction is normalised)."""
        i = bisect.bisect_right(self.times, t)
        if i == 0:
            p = self.positions[0]
        elif i == len(self.times):
            p = self.positions[-1]
        else:
            u = (t - self.times[i - 1]) / (self.times[i] - self.times[i - 1])
            a, b = self.positions[i - 1], self.positions[i]
            p = (a[0] + u * (b[0] - a[0]), a[1] + u * (b[1] - a[1]), a[2] + u * (b[2] - a[2]))
        if self.kind == "dir":
            n = math.hypot(*p)
            return (p[0] / n, p[1] / n, p[2] / n)
        return p


class SyntheticCamera:
    """Frames of an :class:`ObjectPath` (see the module). ``intrinsics``: the camera's model; ``geometry``: the
    rig's (the camera orientation and optical centre at joint angles); ``pose_at(t)``: the rig's pose at a capture
    time (the loop's history)."""

    def __init__(
        self,
        intrinsics: Intrinsics,
        geometry: PanTiltGeometry,
        pose_at: Callable[[float], PoseLike],
        *,
        fps: float = 15.0,
        latency_s: float = 0.1,
        noise_px: float = 0.0,
        dropout: float = 0.0,
        seed: int = 0,
    ) -> None:
        if not (math.isfinite(fps) and 0.0 < fps <= 1000.0):
            raise InputError(f"fps must be within 0 … 1000 frames a second (0 excluded), got {fps!r}")
        for name, value, high in (("latency_s", latency_s, 10.0), ("noise_px", noise_px, 1000.0)):
            if not (math.isfinite(value) and 0.0 <= value <= high):
                raise InputError(f"{name} must be within 0 … {high:g}, got {value!r}")
        if not 0.0 <= dropout < 1.0:
            raise InputError(f"dropout must be a probability within 0 … 1 (1 excluded), got {dropout!r}")
        self.intrinsics = intrinsics
        self.geometry = geometry
        self._pose_at = pose_at
        self.fps, self.latency_s, self.noise_px, self.dropout = float(fps), float(latency_s), noise_px, dropout
        self._random = random.Random(seed)

    def capture(self, path: ObjectPath, start: float, t: float) -> Detection | None:
        """The frame captured at clock time ``t`` of an object that started at ``start``: its detection (``t``
        its capture time), or None when the frame is dropped (out of the image, behind the camera, dropout)."""
        pose = self._pose_at(t)
        where = path.at(t - start)
        if path.kind == "point":
            cx, cy, cz = (float(c) for c in self.geometry.optical_centre(pose.pan, pose.tilt))
            where = (where[0] - cx, where[1] - cy, where[2] - cz)
        orientation = self.geometry.forward(pose.pan, pose.tilt)
        bx, by, bz = (float(c) for c in orientation.conjugate().rotate(where))
        pixel = self.intrinsics.pixel((bx, by, bz))
        lost = self._random.random() < self.dropout
        noise = (self._random.gauss(0.0, self.noise_px), self._random.gauss(0.0, self.noise_px))
        if pixel is None or lost:
            return None
        seen = (pixel[0] + noise[0], pixel[1] + noise[1])
        if not self.intrinsics.contains(*seen):
            return None
        return Detection(seen, t=t)

    def frame_times(self, start: float, duration_s: float) -> list[float]:
        """The capture instants (clock seconds) of a step from ``start`` lasting ``duration_s``."""
        count = math.floor(duration_s * self.fps + 1e-9)
        return [start + k / self.fps for k in range(count + 1)]
