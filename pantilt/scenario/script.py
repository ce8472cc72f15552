"""The script model: moves, holds and keyframed sections on typed targets; parsing, checking and planning.

The script is JSON lines (one step each; blank lines and ``#`` comments are skipped). A step is a target in any
form of :mod:`pantilt.targets` (and ``{"preset": NAME}`` / ``{"park": true}``), with:

- no ``t_s``: a **move** — the rig goes there and arrives; then ``"hold_s": S`` dwells S seconds (default 0);
  ``"speed": X`` (0 < X ≤ 1) scales the axes' max speed and acceleration for that move;
- ``"t_s"``: consecutive such lines are the **keyframes** of a tracked section — the rig first moves to the first
  one, then passes through every keyframe at its time (seconds, increasing, counted from the section's first
  line), along a joint-space path planned through them (:mod:`pantilt.scenario.paths`: a clamped cubic spline,
  or with ``"path": "great_circle"`` on a keyframe the boresight's great circle from it to the next). Presets and
  park are moves only;
- ``"label": "TEXT"``: names the step in the progress lines;
- ``"vehicle": {"ypr_deg": [Y, P, R], "rates_dps": [dY, dP, dR]}`` on a move with a ``hold_s``: the rig rides a
  vehicle for that long — its base's attitude in the world starts at those Euler angles (degrees, the
  convention of ``ypr_deg``) and they change at those rates (°/s) — and holds the step's world-frame target
  meanwhile, solved anew every control cycle (the earth-frame lock a MAVLink autopilot asks for, scripted).
- ``"follow": {...}`` (a step of its own, with a label at most): a **closed-loop tracking** of an object moving in
  the world, seen by a synthetic camera (:mod:`pantilt.vision.synthetic`) and followed by the image tracker —
  ``"points": [[t_s, x, y, z], ...]`` (world metres) or ``"dirs": [[t_s, x, y, z], ...]`` (world directions),
  linear between the samples, with the camera's ``"fps"`` (default 15), ``"latency_s"`` (0.1), ``"noise_px"``
  (0), ``"dropout"`` (0: a probability) and ``"seed"`` (0); the camera model is the config's ``[camera]``. The rig
  first moves to the object's first place. Or ``"replay": "FILE"``: a detector's recorded output (stream lines
  ``{"pixel": ...}``, ``{"bbox": ...}``, ``{"lost": true}``, each with its capture time ``"t"``, read by the one
  stream parser), delivered ``latency_s`` (default 0) after their times (the first line's at the step's start);
  with a target on the line (``{"follow": {"replay": ...}, "pan_deg": 0, "tilt_deg": 10}``) the rig first goes
  there (where it was when the frames were recorded), else it starts where it is.

Every line is checked, every target solved once with continuity and every section's path checked against the
axes' limits before anything moves (:func:`plan`): a bad line is an InputError ``line N: ...``, a section the
limits cannot follow an InputError ``lines N-M: ...``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pantilt._validate import describe, real
from pantilt.errors import InputError
from pantilt.quaternion import Quaternion
from pantilt.scenario.paths import PATHS, AxisLimits, PathKind, SectionPath, minimum_jerk
from pantilt.targets import (
    FORM_KEYS,
    NAMED_KEYS,
    DirectionTarget,
    JointsTarget,
    PointTarget,
    PresetTarget,
    Target,
    parse_stream_line,
    parse_target,
    target_lines,
)
from pantilt.vision.detection import Detection
from pantilt.vision.synthetic import ObjectPath

if TYPE_CHECKING:
    from pantilt.config import RigConfig
    from pantilt.kinematics import JointTarget, PanTiltGeometry
    from pantilt.vision.intrinsics import Intrinsics

__all__ = [
    "FOLLOW_KEYS",
    "MAX_HOLD_S",
    "SCRIPT_KEYS",
    "Follow",
    "Move",
    "Planned",
    "PlannedSection",
    "Script",
    "Section",
    "Step",
    "Vehicle",
    "demo_script",
    "parse_script",
    "plan",
    "presolve",
    "read_script_lines",
]

#: The keys of a script line besides the target's own.
SCRIPT_KEYS = ("hold_s", "t_s", "label", "path", "speed", "follow", "vehicle")
#: The keys of a ``"follow"`` step's object.
FOLLOW_KEYS = ("points", "dirs", "replay", "fps", "latency_s", "noise_px", "dropout", "seed")
MAX_FOLLOW_SAMPLES = 100_000


@dataclass(frozen=True, slots=True)
class Follow:
    """A ``"follow"`` step: the object's path, and the synthetic camera's frame rate (Hz), latency (s), pixel
    noise (px, Gaussian σ), dropout (a probability) and seed; or (``path`` None) the ``replay`` of recorded
    detections, their ``t`` counted from the first one's, delivered ``latency_s`` after it."""

    path: ObjectPath | None
    replay: tuple[Detection, ...] = ()
    fps: float = 15.0
    latency_s: float = 0.1
    noise_px: float = 0.0
    dropout: float = 0.0
    seed: int = 0
    go_first: bool = True  # move to the step's target first (False: a replay without one starts where it is)
MAX_HOLD_S = 3600.0
#: A vehicle's Euler angle rates (°/s) beyond this are a typo (radians given, or a spin no rig follows).
MAX_VEHICLE_RATE_DPS = 720.0
#: The latest ``t_s`` a tracked line may have (a day): beyond that a script is a typo, not a plan.
MAX_T_S = 86400.0
MAX_LABEL = 80


@dataclass(frozen=True, slots=True)
class Vehicle:
    """A vehicle the rig rides during a step: its base's attitude in the world, as intrinsic Z-Y′-X″ Euler angles
    (``ypr_deg``, the convention of a target's ``ypr_deg``), changing at ``rates_dps`` (°/s each) from the step's
    start. Degrees, as the script gives them."""

    ypr_deg: tuple[float, float, float]
    rates_dps: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def attitude(self, t: float) -> Quaternion:
        """The vehicle's attitude ``t`` seconds into the step (a unit quaternion, world ← vehicle)."""
        yaw, pitch, roll = (math.radians(a + r * t) for a, r in zip(self.ypr_deg, self.rates_dps, strict=True))
        return Quaternion.from_euler(yaw, pitch, roll)

    def geometry(self, rig: PanTiltGeometry, t: float) -> PanTiltGeometry:
        """The rig's geometry ``t`` seconds into the step: its mount carried by the vehicle."""
        return rig.with_mount(self.attitude(t) * rig.mount)

    def describe(self) -> str:
        yaw, pitch, roll = self.ypr_deg
        turning = ", ".join(f"{r:g}" for r in self.rates_dps)
        return f"a vehicle at ({yaw:g}°, {pitch:g}°, {roll:g}°) turning ({turning}) °/s"


@dataclass(frozen=True, slots=True)
class Step:
    """One script line: its number, its target, ``t_s`` (a keyframe) or ``hold_s`` (a move: seconds to dwell
    after arriving), a label; ``path``: how a keyframe goes on to the next one (``"joint"`` or
    ``"great_circle"``); ``speed``: a move's scale of the max speed and acceleration (0 < speed ≤ 1);
    ``vehicle``: the vehicle the rig rides during a move's hold (None: a fixed base)."""

    line: int
    target: Target
    t_s: float | None = None
    hold_s: float = 0.0
    label: str | None = None
    path: PathKind = "joint"
    speed: float = 1.0
    follow: Follow | None = None
    vehicle: Vehicle | None = None


@dataclass(frozen=True, slots=True)
class Move:
    """A move: go to the step's target, arrive, hold."""

    step: Step


@dataclass(slots=True)
class Section:
    """A tracked section: its keyframes (steps with ``t_s``), in order."""

    steps: list[Step] = field(default_factory=list)

    @property
    def span_s(self) -> float:
        """Seconds from the first step to the last."""
        return float(self.steps[-1].t_s or 0.0) - float(self.steps[0].t_s or 0.0)

    @property
    def lines(self) -> str:
        """``"N-M"``: the lines of its first and last keyframe (``"N"`` for one)."""
        first, last = self.steps[0].line, self.steps[-1].line
        return f"{first}-{last}" if last != first else str(first)


Script = list[Move | Section]


@dataclass(frozen=True, slots=True)
class PlannedSection:
    """A tracked section with its planned joint-space path (checked against the limits)."""

    section: Section
    path: SectionPath


#: What the runner plays: moves, and sections with their paths.
Planned = Move | PlannedSection


# --------------------------------------------------------------------------- parsing


def _finite_number(value: Any, what: str) -> float:
    # A JSON number (not a bool) that pantilt._validate.real takes: finite, and an integer within float range.
    if not isinstance(value, bool) and isinstance(value, int | float):
        with contextlib.suppress(InputError):
            return real(value, what)
        if isinstance(value, int):
            raise ValueError(f"{what} must be a finite number, got {describe(value)} (too large for a float)")
    raise ValueError(f"{what} must be a finite number, got {json.dumps(value)}")


def _reject_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a number here (NaN and infinities are refused)")


def _parse_step(number: int, text: str, config: RigConfig) -> Step:
    """One script line → a Step; ValueError naming the problem (the caller adds the line number)."""
    try:
        data = json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as exc:
        raise ValueError(f"not valid JSON: {exc.msg} (column {exc.colno})") from None
    except RecursionError:
        raise ValueError("not valid JSON: nested too deeply") from None
    if not isinstance(data, dict):
        raise ValueError(f"expected a JSON object, got {type(data).__name__}")
    if "current_deg" in data:
        raise ValueError("current_deg has no place in a script: the rig's own pose carries the continuity")
    keys = FORM_KEYS + NAMED_KEYS + SCRIPT_KEYS
    unknown = [k for k in data if k not in keys]
    if unknown:
        raise ValueError(f"unknown key {unknown[0]!r} (keys: {', '.join(keys)})")
    label = data.get("label")
    if label is not None and (not isinstance(label, str) or len(label) > MAX_LABEL):
        raise ValueError(f"label must be a string of at most {MAX_LABEL} characters")
    if "follow" in data:
        others = [k for k in data if k in SCRIPT_KEYS and k not in ("follow", "label")]
        if others:
            raise ValueError(f"follow is a step of its own: {others[0]!r} does not go with it (a label may)")
        if config.camera is None:
            raise ValueError("follow needs the camera's intrinsics: add a [camera] table to the rig config")
        follow = _parse_follow(data["follow"], config.camera.intrinsics)
        form = {k: v for k, v in data.items() if k not in SCRIPT_KEYS}
        target: Target | None = None
        if form:  # where the rig goes first
            if follow.path is not None:
                raise ValueError("a follow of points or dirs starts at the object's first place: give no target")
            target = _target_of(form, config)
        elif follow.path is not None:
            first = follow.path.positions[0]
            target = PointTarget(first) if follow.path.kind == "point" else DirectionTarget(first)
        if target is None:  # a replay without a target starts where the rig is (the plan solves a stand-in)
            follow = dataclasses.replace(follow, go_first=False)
        return Step(number, target if target is not None else _HERE, label=label, follow=follow)
    t_s = None
    if "t_s" in data:
        t_s = _finite_number(data["t_s"], "t_s")
        if not 0.0 <= t_s <= MAX_T_S:
            raise ValueError(f"t_s must be within 0 .. {MAX_T_S:g} s (a day), got {t_s:g}")
    hold_s = 0.0
    if "hold_s" in data:
        hold_s = _finite_number(data["hold_s"], "hold_s")
        if not 0.0 <= hold_s <= MAX_HOLD_S:
            raise ValueError(f"hold_s must be within 0 .. {MAX_HOLD_S:g} s, got {hold_s:g}")
        if t_s is not None:
            raise ValueError("hold_s applies to a move; in a tracked section the next line's t_s sets the timing")
    speed = 1.0
    if "speed" in data:
        speed = _finite_number(data["speed"], "speed")
        if not 0.0 < speed <= 1.0:
            raise ValueError(f"speed must be a scale of the max speed within 0 < speed <= 1, got {speed:g}")
        if t_s is not None:
            raise ValueError("speed applies to a move; in a tracked section the keyframes' t_s set the speed")
    path: PathKind = "joint"
    if "path" in data:
        if data["path"] not in PATHS:
            choices = ", ".join(json.dumps(p) for p in PATHS)
            raise ValueError(f"path must be one of {choices}, got {_shown(data['path'])}")
        if t_s is None:
            raise ValueError("path applies to a keyframe (a line with t_s): how the rig goes on to the next one")
        path = "great_circle" if data["path"] == "great_circle" else "joint"
    vehicle = _parse_vehicle(data["vehicle"], t_s, hold_s) if "vehicle" in data else None
    form = {k: v for k, v in data.items() if k not in SCRIPT_KEYS}
    if not form:
        raise ValueError("no target: give one of quat, ypr_deg, dir, point, pan_deg + tilt_deg, preset or park")
    target = _target_of(form, config)
    if isinstance(target, PresetTarget) and t_s is not None:
        which = "park" if target.park else "preset"
        raise ValueError(f"{which} is a move: it cannot be part of a tracked section (t_s)")
    if vehicle is not None and isinstance(target, PresetTarget | JointsTarget):
        raise ValueError(
            "a vehicle step holds a pointing in the world while the base turns: give quat, ypr_deg, dir, point or "
            "geo (joint angles and presets are the base's own)"
        )
    return Step(number, target, t_s, hold_s, label, path, speed, vehicle=vehicle)


def _parse_vehicle(value: Any, t_s: float | None, hold_s: float) -> Vehicle:
    """``{"ypr_deg": [Y, P, R], "rates_dps": [dY, dP, dR]}`` (rates optional) on a move with a hold."""
    if t_s is not None or hold_s <= 0.0:
        raise ValueError("vehicle applies to a move with a hold_s: how long the rig rides the vehicle")
    if not isinstance(value, dict) or "ypr_deg" not in value or set(value) - {"ypr_deg", "rates_dps"}:
        raise ValueError('vehicle must be {"ypr_deg": [yaw, pitch, roll], "rates_dps": [yaw, pitch, roll]}')

    def triple(key: str, bound: float) -> tuple[float, float, float]:
        items = value[key]
        if not isinstance(items, list) or len(items) != 3:
            raise ValueError(f"vehicle.{key} must be 3 numbers, got {_shown(items)}")
        numbers = tuple(_finite_number(v, f"vehicle.{key}") for v in items)
        if any(abs(n) > bound for n in numbers):
            raise ValueError(f"vehicle.{key} must be within ±{bound:g}, got {_shown(items)}")
        return numbers[0], numbers[1], numbers[2]

    rates = triple("rates_dps", MAX_VEHICLE_RATE_DPS) if "rates_dps" in value else (0.0, 0.0, 0.0)
    return Vehicle(triple("ypr_deg", 360.0), rates)


def _target_of(form: dict[str, Any], config: RigConfig) -> Target:
    presets = {name: preset.target for name, preset in config.presets.items()}
    try:
        return parse_target(form, presets=presets, park=config.control.park.target, source=config.source)
    except InputError as exc:
        raise ValueError(str(exc)) from None


#: The target of a replay step that names none: the rig starts where it is (the runner does not move it).
_HERE = JointsTarget(0.0, 0.0)


def _read_replay(name: Any, camera: Intrinsics) -> tuple[Detection, ...]:
    """The detections of a recorded file (the stream forms, each with ``"t"``), their times from the first."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"follow.replay must be the path of a file of detection lines, got {_shown(name)}")
    try:
        text = Path(name).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise ValueError(f"follow.replay: cannot read {name}: {reason}") from None
    found: list[Detection] = []
    for number, line in target_lines(text.splitlines()):
        try:
            item = parse_stream_line(line, camera=camera)
            if not isinstance(item, Detection):
                raise InputError("a replay holds detections (pixel, bbox, lost), not targets")
            if item.t is None:
                raise InputError('every replayed detection needs its capture time "t" (seconds)')
            if found and item.t < (found[-1].t or 0.0):
                raise InputError(f'"t" {item.t:g} is before the line before\'s: frames come in their order')
        except InputError as exc:
            raise ValueError(f"follow.replay {name} line {number}: {exc}") from None
        found.append(item)
    if not found:
        raise ValueError(f"follow.replay {name} has no detection lines")
    t0 = found[0].t or 0.0
    return tuple(dataclasses.replace(d, t=(d.t or 0.0) - t0) for d in found)


def _parse_follow(data: Any, camera: Intrinsics) -> Follow:
    """A ``"follow"`` object → :class:`Follow`; ValueError naming the key."""
    if not isinstance(data, dict):
        raise ValueError('follow must be an object: {"points": [[t_s, x, y, z], ...], "fps": 15, ...}')
    unknown = [k for k in data if k not in FOLLOW_KEYS]
    if unknown:
        raise ValueError(f"unknown key {unknown[0]!r} in follow (keys: {', '.join(FOLLOW_KEYS)})")
    kinds = [k for k in ("points", "dirs", "replay") if k in data]
    if len(kinds) != 1:
        raise ValueError(
            'follow needs the object\'s path, "points" (world metres) or "dirs" (directions), or a "replay" file: '
            "one of them"
        )
    if kinds[0] == "replay":
        camera_keys = [k for k in ("fps", "noise_px", "dropout", "seed") if k in data]
        if camera_keys:
            raise ValueError(f"follow.{camera_keys[0]} is the synthetic camera's: a replay has its own frames")
        latency = _finite_number(data.get("latency_s", 0.0), "follow.latency_s")
        if not 0.0 <= latency <= 10.0:
            raise ValueError(f"follow.latency_s must be within 0 .. 10, got {latency:g}")
        return Follow(None, _read_replay(data["replay"], camera), latency_s=latency)
    samples = data[kinds[0]]
    if not isinstance(samples, list) or not 1 <= len(samples) <= MAX_FOLLOW_SAMPLES:
        raise ValueError(f'follow.{kinds[0]} must be a list of [t_s, x, y, z] (1 to {MAX_FOLLOW_SAMPLES})')
    times: list[float] = []
    positions: list[tuple[float, float, float]] = []
    for i, sample in enumerate(samples):
        if not isinstance(sample, list) or len(sample) != 4:
            raise ValueError(f"follow.{kinds[0]}[{i}] must be [t_s, x, y, z], got {_shown(sample)}")
        t, x, y, z = (_finite_number(v, f"follow.{kinds[0]}[{i}]") for v in sample)
        if not 0.0 <= t <= MAX_T_S or (times and t <= times[-1]):
            raise ValueError(f"follow.{kinds[0]}[{i}]: t_s must increase, within 0 .. {MAX_T_S:g} s, got {t:g}")
        times.append(t)
        positions.append((x, y, z))
    settings: dict[str, Any] = {}
    for key, low, high in (("fps", 0.0, 1000.0), ("latency_s", 0.0, 10.0), ("noise_px", 0.0, 1000.0),
                           ("dropout", 0.0, 1.0)):
        if key in data:
            value = _finite_number(data[key], f"follow.{key}")
            if not low <= value <= high or (key == "fps" and value == 0.0) or (key == "dropout" and value == 1.0):
                raise ValueError(f"follow.{key} must be within {low:g} .. {high:g}, got {value:g}")
            settings[key] = value
    if "seed" in data:
        seed = data["seed"]
        if isinstance(seed, bool) or not isinstance(seed, int):
            raise ValueError(f"follow.seed must be an integer, got {_shown(seed)}")
        settings["seed"] = seed
    kind: Any = "point" if kinds[0] == "points" else "dir"
    try:
        path = ObjectPath(kind, tuple(times), tuple(positions))
    except InputError as exc:
        raise ValueError(f"follow.{kinds[0]}: {exc}") from None
    return Follow(path, **settings)


def _shown(value: Any) -> str:
    text = json.dumps(value)
    return text if len(text) <= 40 else text[:39] + "…"


def parse_script(lines: Iterable[tuple[int, str]], config: RigConfig) -> Script:
    """The whole script → moves and sections; InputError ``line N: ...`` for the first bad line. Nothing is
    run."""
    script: Script = []
    section: Section | None = None
    for number, text in lines:
        stripped = text.strip()
        if not stripped or stripped.startswith("#"):
            continue
        try:
            step = _parse_step(number, stripped, config)
            if step.t_s is None:
                _check_section_end(section)
                section = None
                script.append(Move(step))
                continue
            if section is not None:
                previous = section.steps[-1]
                assert previous.t_s is not None
                if step.t_s <= previous.t_s:
                    raise ValueError(
                        f"t_s {step.t_s:g} is not after {previous.t_s:g} (line {previous.line}): the times of a "
                        "tracked section must increase"
                    )
            else:
                section = Section()
                script.append(section)
            section.steps.append(step)
        except ValueError as exc:
            raise InputError(f"line {number}: {exc}") from None
    _check_section_end(section)
    if not script:
        raise InputError("the script has no targets")
    return script


def _check_section_end(section: Section | None) -> None:
    """A section's last keyframe has no next one for a ``path`` to lead to."""
    if section is None:
        return
    last = section.steps[-1]
    if last.path != "joint":
        raise InputError(
            f"line {last.line}: path {json.dumps(last.path)} leads from a keyframe to the next one, and this is the "
            "last keyframe of its section"
        )


def read_script_lines(text: str) -> list[tuple[int, str]]:
    """A script's text as numbered lines (1-based)."""
    return list(enumerate(text.splitlines(), start=1))


def presolve(script: Script, geometry: PanTiltGeometry) -> None:
    """Solve every target once, with continuity, before anything moves: a target the kinematics refuses (a
    look-at point at the optical centre, say) is an InputError naming its line now, not in mid-run. (:func:`plan`
    does this and checks the sections' paths against the limits too.)"""
    for _ in _solved(script, geometry, None):
        pass


def _solved(
    script: Iterable[Move | Section], geometry: PanTiltGeometry, start: tuple[float, float] | None
) -> Iterator[tuple[Move | Section, list[JointTarget]]]:
    """Every part with the solutions of its targets, solved with continuity from ``start`` (radians; None: (0, 0))
    as the run will solve them; InputError ``line N: ...`` for a target the kinematics refuses."""
    current = start
    for part in script:
        steps = [part.step] if isinstance(part, Move) else part.steps
        solutions = []
        for step in steps:
            # A vehicle step is checked where it starts: its base as the vehicle carries it then.
            on = step.vehicle.geometry(geometry, 0.0) if step.vehicle is not None else geometry
            try:  # not strict: a target beyond the limits gets the nearest pointing (clamped, and reported)
                solution = step.target.solve(on, current=current)
            except ValueError as exc:  # InputError, or the kinematics' own refusal
                raise InputError(f"line {step.line}: {exc}") from None
            solutions.append(solution)
            current = (float(solution.pan), float(solution.tilt))
        yield part, solutions


def plan(script: Script, config: RigConfig, *, start: tuple[float, float] | None = None) -> list[Planned]:
    """Check the whole script before anything moves: every target solved with continuity from ``start`` (the
    rig's pose, radians; None: (0, 0)), and every tracked section's joint-space path planned through its
    keyframes and checked against the joint limits, max speed and max acceleration of both axes.

    Returns the parts to play: moves as they are, sections with their paths. InputError ``line N: ...`` for a
    target that cannot be solved, ``lines N-M: ...`` (the keyframes of the stretch) for a path the limits cannot
    follow, saying which axis and what it would need."""
    geometry = config.geometry()
    limits = AxisLimits.of(config)
    period = config.control.period_s
    planned: list[Planned] = []
    for part, solutions in _solved(script, geometry, start):
        if isinstance(part, Move):
            planned.append(part)
            continue
        steps = part.steps
        t0 = float(steps[0].t_s or 0.0)
        path = SectionPath(
            [float(s.t_s or 0.0) - t0 for s in steps], solutions, [s.path for s in steps[:-1]], geometry
        )
        refused = path.check(limits, period)
        if refused is not None:
            index, why = refused
            a, b = steps[index], steps[index + 1]
            raise InputError(f"lines {a.line}-{b.line} (t_s {a.t_s:g} to {b.t_s:g}): {why}")
        planned.append(PlannedSection(part, path))
    return planned


# --------------------------------------------------------------------------- the built-in demo


def demo_script(config: RigConfig) -> list[tuple[int, str]]:
    """The demo as script lines. Targets are laid out in the rig's base frame (so an upside-down rig gets the
    same show) and turned into the world frame: presets, a walk across a room 3 m ahead tracked with look-at,
    a pass over the pole (the zenith for an upright rig) as moves, a ball on a circle 2 m ahead (keyframes at
    25 Hz), park."""
    mount = config.mount.orientation()
    origin = config.mount.position_m

    def world_dir(x: float, y: float, z: float) -> list[float]:
        return [round(float(c), 9) for c in mount.rotate((x, y, z))]

    def world_point(x: float, y: float, z: float) -> list[float]:
        v = mount.rotate((x, y, z))
        return [round(float(o + c), 9) for o, c in zip(origin, v, strict=True)]

    steps: list[dict[str, Any]] = []
    names = list(config.presets)[:4]
    for i, name in enumerate(names):
        steps.append({"preset": name, "hold_s": 0.3, **({"label": "presets"} if i == 0 else {})})
    if len(names) > 1:
        steps.append({"preset": names[0], "hold_s": 0.3})
    # A person walking across the room, 3 m ahead, 1 m/s.
    walk = [(0.0, (3.0, 2.0, -0.3)), (4.0, (3.0, -2.0, -0.3)), (5.6, (1.8, -2.5, -0.3)), (6.0, (1.8, -2.5, -0.3))]
    for i, (t, p) in enumerate(walk):
        step: dict[str, Any] = {"point": world_point(*p), "t_s": t}
        if i == 0:
            step["label"] = "look-at sweep across a room"
        steps.append(step)
    # Up ahead, through the pole (pan is kept there), over the top to behind: the pan turns 168.7° the short way.
    steps.append({"dir": world_dir(1.0, 0.0, 1.0), "hold_s": 0.2, "label": "a pass through the zenith"})
    steps.append({"dir": world_dir(0.0, 0.0, 1.0), "hold_s": 0.2})
    steps.append({"dir": world_dir(-1.0, 0.2, 1.0), "hold_s": 0.2})
    # A ball on a vertical circle 2 m ahead, radius 0.5 m, one turn in 5 s, keyframes at 25 Hz. It speeds up from
    # rest and slows down to rest (minimum-jerk timing): a ball at full speed from the first keyframe would ask the
    # rig, at rest there, for an acceleration beyond its limits, and the section would be refused.
    frames = 125
    for k in range(frames + 1):
        a = 2.0 * math.pi * minimum_jerk(k / frames)
        p = (2.0, 0.5 * math.sin(a), 0.3 + 0.5 * math.cos(a))
        step = {"point": world_point(*p), "t_s": round(5.0 * k / frames, 6)}
        if k == 0:
            step["label"] = "a tracked circle"
        steps.append(step)
    steps.append({"park": True, "label": "park"})
    return [(i, json.dumps(s)) for i, s in enumerate(steps, start=1)]
