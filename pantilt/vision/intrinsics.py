"""The camera's intrinsics: pixels ↔ rays, OpenCV's pinhole model with its plumb-bob distortion, and no OpenCV.

Conventions (docs/conventions.md, "The image"): pixels are OpenCV's — ``u`` to the right, ``v`` down, ``(0, 0)``
the centre of the top-left pixel, so a ``width × height`` image spans ``−½ … width − ½`` by ``−½ … height − ½``.
``K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` in pixels; the distortion is ``(k1, k2, p1, p2, k3)`` in OpenCV's
order. A point ``(X, Y, Z)`` of the **optical frame** (z forward, x right, y down: ROS's ``*_optical_frame``)
has normalised coordinates ``x = X/Z``, ``y = Y/Z``; with ``r² = x² + y²``::

    x' = x (1 + k1 r² + k2 r⁴ + k3 r⁶) + 2 p1 x y + p2 (r² + 2 x²)
    y' = y (1 + k1 r² + k2 r⁴ + k3 r⁶) + p1 (r² + 2 y²) + 2 p2 x y
    u = fx x' + cx,   v = fy y' + cy

(``cv2.projectPoints``). Its inverse (``cv2.undistortPoints``) has no closed form: :meth:`Intrinsics.normalize`
solves it by Newton's method on the model above, to 1e-12 of a normalised unit (1e-9 px), where OpenCV's
default stops after five fixed-point steps. The ray of a pixel in pantilt's **camera body frame** (x forward,
y left, z up) is ``(1, −x, −y)``, normalised.

Why no OpenCV at run time: the model is the twenty lines above, OpenCV is 60 MB, and the controller takes
detections from any detector. The tests hold this module to OpenCV (``cv2.projectPoints``,
``cv2.undistortPoints``) over the whole image, distortion included.

:func:`read_calibration_yaml` reads the YAML that ROS's ``camera_calibration`` (``ost.yaml``) and OpenCV's
``cv::FileStorage`` write (``image_width``, ``image_height``, ``camera_matrix``, ``distortion_coefficients``).
It parses that subset of YAML itself — block mappings by indentation, flow lists of numbers (over several lines
too), scalars, comments, the ``%YAML:1.0`` header and OpenCV's ``!!opencv-matrix`` tags — and refuses anything
else naming the line: PyYAML would be a dependency for four keys, and reads neither OpenCV's header nor its tag.

Lengths in pixels, angles in radians.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pantilt._validate import describe, real
from pantilt.errors import InputError

__all__ = [
    "EDGE_MARGIN",
    "Intrinsics",
    "parse_calibration_yaml",
    "read_calibration_yaml",
]

#: How far outside the image a pixel is still taken, as a fraction of the image's width or height: a detector's
#: box clipped at the edge may put its anchor a little beyond it; farther out nothing was calibrated.
EDGE_MARGIN = 0.05
#: Newton's method on the distortion model stops when a step is below this (normalised units).
_NEWTON_TOLERANCE = 1e-12
_NEWTON_STEPS = 50
#: Samples along each image edge when the distortion is checked for folding over.
_EDGE_SAMPLES = 24
_MAX_SIZE_PX = 100_000


def _positive(value: Any, what: str) -> float:
    number = real(value, what)
    if not number > 0.0:
        raise InputError(f"{what} must be > 0, got {describe(value)}")
    return number


@dataclass(frozen=True)
class Intrinsics:
    """A calibrated camera: ``width`` × ``height`` pixels, focal lengths ``fx``, ``fy`` and principal point ``cx``,
    ``cy`` in pixels, ``distortion = (k1, k2, p1, p2, k3)`` (OpenCV's plumb-bob order; zeros: none). Checked when
    built: InputError for a non-positive size or focal length, a principal point outside the image, or a
    distortion that folds the image over itself (then no pixel has one ray)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= _MAX_SIZE_PX:
                raise InputError(f"the image {name} must be a whole number of pixels from 1 to {_MAX_SIZE_PX}, "
                                 f"got {describe(value)}")
        for name in ("fx", "fy"):
            object.__setattr__(self, name, _positive(getattr(self, name), f"the focal length {name}"))
        for name, size in (("cx", self.width), ("cy", self.height)):
            value = real(getattr(self, name), f"the principal point {name}")
            if not -0.5 <= value <= size - 0.5:
                raise InputError(f"the principal point {name} = {value:g} px is outside the image (−0.5 … "
                                 f"{size - 0.5:g})")
            object.__setattr__(self, name, value)
        coefficients = tuple(self.distortion)
        if len(coefficients) != 5:
            raise InputError(f"the distortion must be 5 numbers (k1, k2, p1, p2, k3), got {len(coefficients)}")
        names = ("k1", "k2", "p1", "p2", "k3")
        checked = tuple(real(c, f"the distortion coefficient {n}") for c, n in zip(coefficients, names, strict=True))
        object.__setattr__(self, "distortion", checked)
        self._check_no_fold()

    # ------------------------------------------------------------------ other ways to build one

    @classmethod
    def from_hfov(cls, width: int, height: int, hfov: float) -> Intrinsics:
        """A distortion-free camera of ``width`` × ``height`` square pixels, centred, whose horizontal field of
        view (edge to edge of the image) is ``hfov`` radians (0 < hfov < π)."""
        angle = real(hfov, "the horizontal field of view")
        if not 0.0 < angle < math.pi:
            raise InputError(f"the horizontal field of view must be within 0 … 180°, got {math.degrees(angle):g}°")
        if isinstance(width, bool) or not isinstance(width, int) or width < 1:
            raise InputError(f"the image width must be a whole number of pixels >= 1, got {describe(width)}")
        f = 0.5 * width / math.tan(0.5 * angle)
        return cls(width, height, f, f, 0.5 * (width - 1), 0.5 * (height - 1))

    # ------------------------------------------------------------------ the model

    @property
    def hfov(self) -> float:
        """The horizontal field of view, edge to edge through the principal point, without distortion (rad)."""
        return math.atan((self.cx + 0.5) / self.fx) + math.atan((self.width - 0.5 - self.cx) / self.fx)

    @property
    def vfov(self) -> float:
        """The vertical field of view, as :attr:`hfov` (rad)."""
        return math.atan((self.cy + 0.5) / self.fy) + math.atan((self.height - 0.5 - self.cy) / self.fy)

    @property
    def distorted(self) -> bool:
        """True when any distortion coefficient is non-zero."""
        return any(self.distortion)

    def _distort(self, x: float, y: float) -> tuple[float, float]:
        """Normalised undistorted ``(x, y)`` → normalised distorted ``(x', y')`` (the module's formula)."""
        k1, k2, p1, p2, k3 = self.distortion
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        return (
            x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
        )

    def _jacobian(self, x: float, y: float) -> tuple[float, float, float, float]:
        """``∂(x', y')/∂(x, y)`` of :meth:`_distort`: ``(a, b, c, d)`` = ``[[a, b], [c, d]]``."""
        k1, k2, p1, p2, k3 = self.distortion
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        d_radial = k1 + r2 * (2.0 * k2 + 3.0 * r2 * k3)  # ∂radial/∂(r²)
        a = radial + 2.0 * x * x * d_radial + 2.0 * p1 * y + 6.0 * p2 * x
        b = 2.0 * x * y * d_radial + 2.0 * p1 * x + 2.0 * p2 * y
        c = 2.0 * x * y * d_radial + 2.0 * p1 * x + 2.0 * p2 * y
        d = radial + 2.0 * y * y * d_radial + 6.0 * p1 * y + 2.0 * p2 * x
        return a, b, c, d

    def project(self, x: float, y: float) -> tuple[float, float]:
        """Normalised undistorted coordinates (``X/Z``, ``Y/Z`` of the optical frame) → the pixel ``(u, v)``,
        distortion applied (``cv2.projectPoints``)."""
        xd, yd = self._distort(x, y)
        return (self.fx * xd + self.cx, self.fy * yd + self.cy)

    def _undistort(self, u: float, v: float) -> tuple[float, float] | None:
        """Newton's method on the distortion model from the pixel's distorted normalised coordinates; None when
        it does not converge (far outside the image, where the model turns back)."""
        xd = (u - self.cx) / self.fx
        yd = (v - self.cy) / self.fy
        if not self.distorted:
            return (xd, yd)
        x, y = xd, yd
        for _ in range(_NEWTON_STEPS):
            fx_, fy_ = self._distort(x, y)
            ex, ey = fx_ - xd, fy_ - yd
            a, b, c, d = self._jacobian(x, y)
            det = a * d - b * c
            if not det > 0.0:
                return None  # the model folds here: no unique ray
            dx = (d * ex - b * ey) / det
            dy = (a * ey - c * ex) / det
            x, y = x - dx, y - dy
            if abs(dx) + abs(dy) <= _NEWTON_TOLERANCE * (1.0 + abs(x) + abs(y)):
                return (x, y)
        return None

    def contains(self, u: float, v: float, margin: float = 0.0) -> bool:
        """Whether the pixel ``(u, v)`` lies on the image (``−½ … width − ½``, ``−½ … height − ½``), widened by
        ``margin`` times the image's size on each side."""
        mu, mv = margin * self.width, margin * self.height
        return -0.5 - mu <= u <= self.width - 0.5 + mu and -0.5 - mv <= v <= self.height - 0.5 + mv

    def normalize(self, u: float, v: float, *, what: str = "the pixel") -> tuple[float, float]:
        """The pixel ``(u, v)`` → normalised undistorted ``(x, y)`` (``cv2.undistortPoints``, converged).
        InputError naming ``what`` for a non-finite pixel, or one more than :data:`EDGE_MARGIN` of the image
        outside it."""
        pu, pv = real(u, f"{what}'s u"), real(v, f"{what}'s v")
        if not self.contains(pu, pv, EDGE_MARGIN):
            raise InputError(
                f"{what} ({pu:g}, {pv:g}) is outside the {self.width}×{self.height} image (u −0.5 … "
                f"{self.width - 0.5:g}, v −0.5 … {self.height - 0.5:g}, with {EDGE_MARGIN:.0%} of margin): "
                "nothing is calibrated there; check the detector's image size against [camera]"
            )
        solved = self._undistort(pu, pv)
        if solved is None:  # pragma: no cover - the fold check at construction makes this unreachable
            raise InputError(f"{what} ({pu:g}, {pv:g}): the distortion model has no unique ray there")
        return solved

    def ray(self, u: float, v: float, *, what: str = "the pixel") -> tuple[float, float, float]:
        """The unit ray of the pixel ``(u, v)`` in the camera body frame (x forward, y left, z up):
        ``(1, −x, −y)`` normalised, ``(x, y)`` from :meth:`normalize` (InputError as there)."""
        x, y = self.normalize(u, v, what=what)
        n = math.sqrt(1.0 + x * x + y * y)
        return (1.0 / n, -x / n, -y / n)

    def pixel(self, direction: tuple[float, float, float]) -> tuple[float, float] | None:
        """The pixel where a direction of the camera body frame (any length) is seen, distortion applied; None
        for a direction at or behind the image plane's side (x ≤ 0: the camera cannot see it). The pixel may lie
        outside the image: :meth:`contains` says."""
        bx, by, bz = (real(c, "direction") for c in direction)
        if not bx > 1e-12 * math.sqrt(bx * bx + by * by + bz * bz):
            return None
        return self.project(-by / bx, -bz / bx)

    # ------------------------------------------------------------------ the fold check

    def _check_no_fold(self) -> None:
        """The distortion must map the whole image (with its margin) one to one: along each edge every pixel
        undistorts (Newton converges where the Jacobian stays positive), and the radial term keeps growing out
        to the farthest corner's ray. Coefficients that break this were fitted on a smaller part of the image,
        or belong to another camera."""
        if not self.distorted:
            return
        lo_u, hi_u = -0.5 - EDGE_MARGIN * self.width, self.width - 0.5 + EDGE_MARGIN * self.width
        lo_v, hi_v = -0.5 - EDGE_MARGIN * self.height, self.height - 0.5 + EDGE_MARGIN * self.height
        r_max = 0.0
        for i in range(_EDGE_SAMPLES + 1):
            s = i / _EDGE_SAMPLES
            for u, v in (
                (lo_u + s * (hi_u - lo_u), lo_v),
                (lo_u + s * (hi_u - lo_u), hi_v),
                (lo_u, lo_v + s * (hi_v - lo_v)),
                (hi_u, lo_v + s * (hi_v - lo_v)),
            ):
                solved = self._undistort(u, v)
                if solved is None or not math.isclose(self.project(*solved)[0], u, abs_tol=1e-6):
                    raise InputError(
                        f"the distortion {list(self.distortion)} folds the {self.width}×{self.height} image over "
                        f"itself near pixel ({u:.0f}, {v:.0f}): no ray there; these coefficients do not describe "
                        "this camera over its whole image"
                    )
                r_max = max(r_max, math.hypot(*solved))
        k1, k2, _, _, k3 = self.distortion
        for i in range(1, 201):
            r2 = (r_max * i / 200.0) ** 2
            if not 1.0 + r2 * (3.0 * k1 + r2 * (5.0 * k2 + 7.0 * r2 * k3)) > 0.0:
                raise InputError(
                    f"the distortion {list(self.distortion)} turns back within the image (its radial term "
                    f"shrinks at {math.degrees(math.atan(math.sqrt(r2))):.1f}° off the axis): these coefficients "
                    "do not describe this camera over its whole image"
                )


# --------------------------------------------------------------------------- the calibration file


_KEY_LINE = re.compile(r"^(?P<indent> *)(?P<key>[A-Za-z_][A-Za-z0-9_]*)\s*:(?:\s+(?P<value>.*))?$")
_TAG = re.compile(r"^!!?[A-Za-z0-9_:.-]+\s*")


class _YamlError(InputError):
    pass


def _strip_comment(text: str) -> str:
    # A '#' starts a comment at the line's start or after whitespace (not inside a quoted string: the keys read
    # here have no such strings, and a quoted value is read as a string below).
    quoted = None
    for i, ch in enumerate(text):
        if ch in "\"'":
            quoted = None if quoted == ch else (ch if quoted is None else quoted)
        elif ch == "#" and quoted is None and (i == 0 or text[i - 1] in " \t"):
            return text[:i].rstrip()
    return text.rstrip()


def _scalar(text: str, line: int) -> Any:
    text = _TAG.sub("", text.strip())
    if text.startswith("[") or text.startswith("{"):
        raise _YamlError(f"line {line}: unexpected {text[0]!r}")
    if len(text) >= 2 and text[0] == text[-1] and text[0] in "\"'":
        return text[1:-1]
    for convert in (int, float):
        try:
            return convert(text)
        except ValueError:
            pass
    return text


def _flow_list(text: str, line: int) -> list[Any]:
    inner = text.strip()
    if not (inner.startswith("[") and inner.endswith("]")):
        raise _YamlError(f"line {line}: a list must be [a, b, ...]")
    body = inner[1:-1].strip()
    if not body:
        return []
    if "[" in body or "{" in body:
        raise _YamlError(f"line {line}: nested lists are not part of a calibration file")
    items = body.split(",")
    if items and not items[-1].strip():
        items.pop()  # a trailing comma
    return [_scalar(item, line) for item in items]


def parse_calibration_yaml(text: str) -> dict[str, Any]:
    """The subset of YAML a camera calibration file uses (module documentation) as nested dicts; InputError
    naming the line for anything else."""
    root: dict[str, Any] = {}
    stack: list[tuple[int, dict[str, Any]]] = [(-1, root)]
    lines = text.splitlines()
    i = 0
    while i < len(lines):
        number = i + 1
        raw = _strip_comment(lines[i].replace("\t", "    "))
        i += 1
        stripped = raw.strip()
        if not stripped or stripped.startswith("%") or stripped == "---" or stripped == "...":
            continue
        match = _KEY_LINE.match(raw)
        if match is None:
            raise _YamlError(f"line {number}: expected 'key: value', got {stripped[:40]!r}")
        indent = len(match.group("indent"))
        while stack and indent <= stack[-1][0]:
            stack.pop()
        if not stack:
            raise _YamlError(f"line {number}: bad indentation")
        table = stack[-1][1]
        key = match.group("key")
        if key in table:
            raise _YamlError(f"line {number}: {key!r} given twice")
        value = (match.group("value") or "").strip()
        value = _TAG.sub("", value) if value.startswith("!") else value
        if not value:  # a nested mapping follows, more indented
            child: dict[str, Any] = {}
            table[key] = child
            stack.append((indent, child))
            continue
        if value.startswith("["):
            # A flow list may go on over the next lines until its bracket closes (OpenCV wraps long data).
            while value.count("[") > value.count("]") and i < len(lines):
                value += " " + _strip_comment(lines[i]).strip()
                i += 1
            table[key] = _flow_list(value, number)
            continue
        table[key] = _scalar(value, number)
    return root


def _matrix(data: dict[str, Any], key: str, rows: int, cols: int | tuple[int, ...], source: str) -> list[float]:
    entry = data.get(key)
    if entry is None:
        raise InputError(f"{source}: {key} is missing")
    values = entry.get("data") if isinstance(entry, dict) else entry
    if not isinstance(values, list):
        raise InputError(f"{source}: {key} must have a data list, got {describe(values)}")
    sizes = (cols,) if isinstance(cols, int) else cols
    if len(values) not in tuple(rows * c for c in sizes):
        raise InputError(f"{source}: {key} must have {' or '.join(str(rows * c) for c in sizes)} numbers, got "
                         f"{len(values)}")
    out = []
    for index, value in enumerate(values):
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise InputError(f"{source}: {key} data[{index}] must be a finite number, got {describe(value)}")
        out.append(float(value))
    return out


def read_calibration_yaml(path: str | os.PathLike[str]) -> Intrinsics:
    """The :class:`Intrinsics` in a camera calibration file (ROS ``camera_calibration``'s ``ost.yaml``, or
    OpenCV ``FileStorage`` YAML): ``image_width``, ``image_height``, ``camera_matrix`` (3×3, row-major:
    fx, 0, cx, 0, fy, cy, 0, 0, 1) and ``distortion_coefficients`` (the plumb-bob 5; 4 are k1, k2, p1, p2; an
    8-term rational model is refused, as is any ``distortion_model`` other than ``plumb_bob``). InputError
    naming the file and the key for anything missing or wrong."""
    source = os.fspath(path)
    try:
        text = Path(source).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise InputError(f"cannot read the camera calibration {source}: {reason}") from None
    try:
        data = parse_calibration_yaml(text)
    except _YamlError as exc:
        raise InputError(f"{source}: not a camera calibration file this reader knows: {exc}") from None
    model = data.get("distortion_model", "plumb_bob")
    if model not in ("plumb_bob", "radtan"):
        raise InputError(f"{source}: distortion_model {model!r} is not supported: pantilt models plumb_bob "
                         "(k1, k2, p1, p2, k3), as OpenCV's default")
    for key in ("image_width", "image_height"):
        value = data.get(key)
        if isinstance(value, bool) or not isinstance(value, int):
            raise InputError(f"{source}: {key} must be a whole number of pixels, got {describe(value)}")
    k = _matrix(data, "camera_matrix", 3, 3, source)
    if k[1] != 0.0 or k[3] != 0.0 or k[6:] != [0.0, 0.0, 1.0]:
        raise InputError(f"{source}: camera_matrix must be [fx, 0, cx, 0, fy, cy, 0, 0, 1] (no skew), got {k}")
    d = _matrix(data, "distortion_coefficients", 1, (4, 5), source)
    distortion = (d[0], d[1], d[2], d[3], d[4] if len(d) == 5 else 0.0)
    try:
        return Intrinsics(int(data["image_width"]), int(data["image_height"]), k[0], k[4], k[2], k[5], distortion)
    except InputError as exc:
        raise InputError(f"{source}: {exc}") from None
