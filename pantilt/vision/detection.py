"""Detections: what a detector saw in one frame, as a stream line gives it, and the world ray it means.

The stream-line forms (read by :func:`parse_detection`, which :func:`pantilt.targets.parse_stream_line`
dispatches to — one parser for every stream line)::

    {"pixel": [u, v]}                   an image point (OpenCV's pixels: u right, v down, (0, 0) the centre of
                                        the top-left pixel)
    {"bbox": [x, y, w, h]}              OpenCV's rectangle (top-left corner, width, height, pixels): its centre,
                                        or with "anchor": [fx, fy] that point of it (fractions of w and h:
                                        [0.5, 0.2] is the upper middle, a face in a person's box)
    {"lost": true}                      the detector lost the object: hold now (tracking.on_lost later)

each with optional keys: ``"t"`` (the frame's capture time, seconds on the controller's clock) or ``"age_s"``
(how long before now it was captured; neither: now), ``"range_m"`` (the object's distance from the camera:
then it is aimed at as a world point, parallax exact), ``"id"`` (which object: a string or an integer, to
follow one) and ``"seen_at_deg": [pan, tilt]`` (the rig's joint angles at capture, for ``pantilt solve``
without a rig; a live rig takes them from its pose history). A pixel more than
:data:`~pantilt.vision.intrinsics.EDGE_MARGIN` of the image outside it, a box of zero or negative size, an
anchor outside ``0 … 1``, NaN, a negative age or range: InputError naming the key.

A pixel is a ray of the camera body frame (:meth:`~pantilt.vision.intrinsics.Intrinsics.ray`); through the
camera's world orientation at capture it is a world direction (:func:`world_ray`), and with a range a world
point from the optical centre there.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

from pantilt._validate import real
from pantilt.errors import InputError

if TYPE_CHECKING:
    from pantilt.kinematics import PanTiltGeometry
    from pantilt.quaternion import Quaternion
    from pantilt.vision.intrinsics import Intrinsics

__all__ = ["DETECTION_KEYS", "Detection", "parse_detection", "world_ray"]

#: The keys that make a stream line a detection (one of the first three), and the ones that may go with it.
DETECTION_KEYS = ("pixel", "bbox", "lost")
_WITH = ("anchor", "t", "age_s", "range_m", "id", "seen_at_deg")
_MAX_RANGE_M = 1e8


@dataclass(frozen=True)
class Detection:
    """One detection. ``pixel``: the image point aimed at (for a box, its anchor), None for a ``lost`` line;
    ``bbox``: the box as given (x, y, w, h pixels) or None; ``t``: capture time (controller clock seconds) or
    None; ``age_s``: capture age (s) or None (neither given: captured now); ``range_m``: distance from the
    camera (m) or None; ``id``: the object's id as given, or None; ``seen_at``: the joint angles at capture
    (pan, tilt radians) or None."""

    pixel: tuple[float, float] | None
    bbox: tuple[float, float, float, float] | None = None
    t: float | None = None
    age_s: float | None = None
    range_m: float | None = None
    id: str | int | None = None
    lost: bool = False
    seen_at: tuple[float, float] | None = None

    def capture_time(self, now: float) -> float:
        """When the frame was captured, on the clock whose present is ``now`` (s)."""
        if self.t is not None:
            return self.t
        return now - (self.age_s or 0.0)

    def ray(self, intrinsics: Intrinsics) -> tuple[float, float, float]:
        """The unit ray of :attr:`pixel` in the camera body frame (x forward, y left, z up)."""
        if self.pixel is None:
            raise InputError("a lost line has no pixel: it gives no ray")
        what = "the bbox's anchor" if self.bbox is not None else '"pixel"'
        return intrinsics.ray(*self.pixel, what=what)


def world_ray(
    detection: Detection, intrinsics: Intrinsics, orientation: Quaternion
) -> tuple[float, float, float]:
    """The detection's ray in the world: its body-frame ray rotated by the camera's world orientation at
    capture (unit quaternion, :meth:`PanTiltGeometry.forward` of the joint angles then)."""
    x, y, z = orientation.rotate(detection.ray(intrinsics))
    return (float(x), float(y), float(z))


def world_aim(
    detection: Detection, intrinsics: Intrinsics, geometry: PanTiltGeometry, pan: float, tilt: float
) -> tuple[Literal["dir", "point"], tuple[float, float, float]]:
    """What the detection asks to aim at, seen with the rig at ``(pan, tilt)`` (radians): ``("dir", d)``, a
    world direction, or with a range ``("point", p)``, the world point ``range_m`` along the ray from the
    optical centre (metres)."""
    ray = world_ray(detection, intrinsics, geometry.forward(pan, tilt))
    if detection.range_m is None:
        return "dir", ray
    cx, cy, cz = (float(c) for c in geometry.optical_centre(pan, tilt))
    r = detection.range_m
    return "point", (cx + r * ray[0], cy + r * ray[1], cz + r * ray[2])


def _shown(value: Any) -> str:
    try:
        text = json.dumps(value)
    except (TypeError, ValueError):
        text = repr(value)
    return text if len(text) <= 60 else text[:59] + "…"


def _numbers(data: Mapping[str, Any], key: str, count: int, meaning: str) -> list[float]:
    value = data[key]
    if not isinstance(value, list) or len(value) != count:
        raise InputError(f'"{key}" must be a list of {count} numbers ({meaning}), got {_shown(value)}')
    out = []
    for i, v in enumerate(value):
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise InputError(f'"{key}"[{i}] must be a number, got {_shown(v)}')
        out.append(real(v, f'"{key}"[{i}]'))
    return out


def _number(data: Mapping[str, Any], key: str) -> float:
    value = data[key]
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise InputError(f'"{key}" must be a number, got {_shown(value)}')
    return real(value, f'"{key}"')


def parse_detection(data: Mapping[str, Any], intrinsics: Intrinsics | None) -> Detection:
    """A :class:`Detection` from a decoded stream line holding one of :data:`DETECTION_KEYS`; the pixel checked
    on ``intrinsics`` (None: there is no ``[camera]``, and a pixel or box line is refused saying so).
    InputError naming the key for anything wrong (module documentation)."""
    forms = [k for k in DETECTION_KEYS if k in data]
    unknown = sorted(set(data) - set(DETECTION_KEYS) - set(_WITH))
    if unknown:
        raise InputError(
            f"unknown key{'s' if len(unknown) > 1 else ''} {', '.join(json.dumps(k) for k in unknown)} in a "
            f"detection line; expected pixel, bbox (with anchor) or lost, and optionally {', '.join(_WITH[1:])}"
        )
    if len(forms) != 1:
        raise InputError(f"more than one detection form ({', '.join(forms)}): give exactly one")
    form = forms[0]
    if "anchor" in data and form != "bbox":
        raise InputError('"anchor" goes with "bbox": {"bbox": [x, y, w, h], "anchor": [0.5, 0.2]}')
    if "t" in data and "age_s" in data:
        raise InputError('give the capture time as "t" or as "age_s", not both')
    t = _number(data, "t") if "t" in data else None
    age = _number(data, "age_s") if "age_s" in data else None
    if age is not None and age < 0.0:
        raise InputError(f'"age_s" must be >= 0 (seconds before now), got {age:g}: a frame from the future')
    rng = _number(data, "range_m") if "range_m" in data else None
    if rng is not None and not 0.0 < rng <= _MAX_RANGE_M:
        raise InputError(f'"range_m" must be a distance in metres, > 0 and at most {_MAX_RANGE_M:g}, got {rng:g}')
    ident = data.get("id")
    if ident is not None and (isinstance(ident, bool) or not isinstance(ident, str | int)):
        raise InputError(f'"id" must be a string or an integer (which object), got {_shown(ident)}')
    seen_at = None
    if "seen_at_deg" in data:
        pan, tilt = _numbers(data, "seen_at_deg", 2, "pan, tilt in degrees at capture")
        seen_at = (math.radians(pan), math.radians(tilt))
    common: dict[str, Any] = {"t": t, "age_s": age, "range_m": rng, "id": ident, "seen_at": seen_at}
    if form == "lost":
        if data["lost"] is not True:
            raise InputError('lost takes true: {"lost": true}')
        if rng is not None or seen_at is not None:
            raise InputError('a lost line has no pixel: "range_m" and "seen_at_deg" do not go with it')
        return Detection(None, lost=True, **common)
    if intrinsics is None:
        raise InputError(
            f'a "{form}" line needs the camera\'s intrinsics: add a [camera] table to the rig config (width_px, '
            "height_px, fx_px, fy_px, cx_px, cy_px; or hfov_deg; or intrinsics_file)"
        )
    bbox = None
    if form == "pixel":
        u, v = _numbers(data, "pixel", 2, "u, v in pixels")
        what = '"pixel"'
    else:
        x, y, w, h = _numbers(data, "bbox", 4, "x, y, width, height in pixels")
        if not (w > 0.0 and h > 0.0):
            raise InputError(f'"bbox" must have a width and a height > 0 (x, y, w, h), got {w:g} × {h:g}')
        fx, fy = _numbers(data, "anchor", 2, "fractions of the box's width and height") if "anchor" in data else (
            0.5,
            0.5,
        )
        if not (0.0 <= fx <= 1.0 and 0.0 <= fy <= 1.0):
            raise InputError(f'"anchor" must be fractions of the box from 0 to 1, got [{fx:g}, {fy:g}]')
        # OpenCV's rectangle covers the pixels x … x + w − 1, so its area spans x − ½ … x + w − ½ (pixel centres
        # are whole numbers): the anchor is that fraction of the area, the centre x + (w − 1)/2.
        u, v = x - 0.5 + fx * w, y - 0.5 + fy * h
        bbox = (x, y, w, h)
        what = '"bbox"'
    intrinsics.normalize(u, v, what=what)  # outside the image (beyond the margin): refused now, naming the key
    return Detection((u, v), bbox, **common)
