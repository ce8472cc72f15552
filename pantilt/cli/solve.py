"""``pantilt solve``: the kinematics from the command line — a target in, joint angles out, nothing moves.

One target (``--quat``, ``--ypr``, ``--dir``, ``--point`` or ``--geo``) or a stream of JSON lines (``--stdin``,
the format of :mod:`pantilt.targets`, continuity carried from line to line). The geometry is the rig's: the
built-in simulated rig the other commands drive, or a rig config's (``--config``), with optional overrides of the
limits and the mount. A place on the globe (``--geo``, or a ``{"geo": ...}`` line) also gets its azimuth and
elevation from the rig and its range (``azimuth_deg``, ``elevation_deg``, ``range_m``).
Angles on the command line are in degrees; JSON output names its units (``_deg``, ``_rad``).

Imports beyond argparse happen in the handler, so ``pantilt --help`` stays fast.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import TYPE_CHECKING, Any, TextIO

from pantilt.cli._common import add_geo_args, check_altitude_flag, finite_floats, geo_extra, geo_target
from pantilt.errors import InputError

if TYPE_CHECKING:
    from pantilt.config import RigConfig
    from pantilt.joint import Joint
    from pantilt.kinematics import JointTarget, PanTiltGeometry
    from pantilt.targets import Target
    from pantilt.vision import Intrinsics


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "solve",
        help="solve a target into pan/tilt joint angles (no servo moves)",
        description="Decompose a target into pan/tilt joint angles with the rig's limits, mount and "
        "continuity. Angles in degrees, distances in metres, world frame.",
        epilog='--stdin reads JSON lines: {"quat": [w, x, y, z]}, {"quat_xyzw": [x, y, z, w]}, '
        '{"ypr_deg": [y, p, r]}, {"dir": [x, y, z]}, {"point": [x, y, z]} or '
        '{"pan_deg": p, "tilt_deg": t}, optionally with "current_deg": [pan, tilt]; it writes one JSON '
        'line per target line, with its "line" number (a bad line gets {"line": N, "error": ...}); blank lines '
        'and lines starting with # are skipped; it exits 1 if any line failed. {"geo": [lat, lon, h]} (WGS84 '
        'degrees, metres; "altitude": "msl" or "relative") aims at a place through the config\'s [site]. A '
        'detector\'s {"pixel": [u, v], "seen_at_deg": [pan, tilt]} or {"bbox": [x, y, w, h], "seen_at_deg": '
        '[...]} (optionally "range_m") aims at what the camera saw there, through the config\'s [camera]. Without '
        "--config the geometry is the built-in simulated rig's (camera offset and example site included), as for "
        "the other commands.",
    )
    target = p.add_mutually_exclusive_group(required=True)
    target.add_argument("--quat", nargs=4, metavar=("W", "X", "Y", "Z"), help="world orientation, scalar first")
    target.add_argument(
        "--ypr", nargs=3, metavar=("YAW", "PITCH", "ROLL"), help="world orientation, intrinsic Z-Y'-X'' Euler, degrees"
    )
    target.add_argument("--dir", nargs=3, metavar=("X", "Y", "Z"), help="world boresight direction")
    target.add_argument("--point", nargs=3, metavar=("X", "Y", "Z"), help="world point to look at, metres")
    add_geo_args(target, p)
    target.add_argument(
        "--pixel",
        nargs=2,
        metavar=("U", "V"),
        help="a pixel of the camera's image (OpenCV's: u right, v down), seen with the rig at --seen-at; needs "
        "the config's [camera]",
    )
    target.add_argument("--stdin", action="store_true", help="read JSON-line targets from stdin")
    p.add_argument(
        "--seen-at",
        nargs=2,
        metavar=("PAN_DEG", "TILT_DEG"),
        help="with --pixel: the rig's joint angles when the frame was captured, degrees",
    )
    p.add_argument(
        "--current", nargs=2, metavar=("PAN", "TILT"), help="joint angles to move from, degrees (default 0 0)"
    )
    p.add_argument(
        "--config", metavar="FILE", help="rig config (TOML): geometry, limits and servo calibration (adds ticks)"
    )
    p.add_argument("--pan-limits-deg", nargs=2, metavar=("LO", "HI"), help="override the pan limits, degrees")
    p.add_argument("--tilt-limits-deg", nargs=2, metavar=("LO", "HI"), help="override the tilt limits, degrees")
    p.add_argument(
        "--mount-ypr-deg",
        nargs=3,
        metavar=("YAW", "PITCH", "ROLL"),
        help="override the mount (base in the world), degrees; 0 0 180 is a ceiling mount",
    )
    p.add_argument("--strict", action="store_true", help="refuse a target beyond the limits instead of clamping")
    p.add_argument("--json", action="store_true", help="print JSON (one object per target)")
    p.set_defaults(handler=_solve)


def _geometry(args: argparse.Namespace) -> tuple[PanTiltGeometry, RigConfig | None]:
    from pantilt.cli import UsageError
    from pantilt.config import default_config, load_config
    from pantilt.kinematics import PanTiltGeometry
    from pantilt.quaternion import Quaternion

    # Without --config: the built-in rig, the one `aim` and `look-at` drive (its camera offset included); the
    # ticks are shown for a config the user named.
    config = load_config(args.config) if args.config else None
    base = (config or default_config()).geometry()
    kwargs: dict[str, Any] = {
        "pan_limits": base.pan_limits,
        "tilt_limits": base.tilt_limits,
        "mount": base.mount,
        "camera_offset": base.camera_offset,
        "position": base.position,
        "tilt_axis_offset": base.tilt_axis_offset,
        "site": base.site,
    }
    for flag, key in (("pan_limits_deg", "pan_limits"), ("tilt_limits_deg", "tilt_limits")):
        values = getattr(args, flag)
        if values is not None:
            lo, hi = finite_floats(values, "--" + flag.replace("_", "-"))
            if lo > hi:
                raise UsageError(f"--{flag.replace('_', '-')}: low {lo:g} is above high {hi:g}")
            kwargs[key] = (math.radians(lo), math.radians(hi))
    if args.mount_ypr_deg is not None:
        yaw, pitch, roll = (math.radians(v) for v in finite_floats(args.mount_ypr_deg, "--mount-ypr-deg"))
        kwargs["mount"] = Quaternion.from_euler(yaw, pitch, roll)
    try:
        return PanTiltGeometry(**kwargs), config
    except ValueError as exc:  # InputError naming the bad limit: a usage error here
        raise UsageError(str(exc)) from None


def _result(target: JointTarget, joints: tuple[Joint, Joint] | None) -> dict[str, Any]:
    out: dict[str, Any] = {
        "pan_deg": math.degrees(target.pan),
        "tilt_deg": math.degrees(target.tilt),
        "roll_residual_deg": math.degrees(target.roll_residual),
        "pointing_error_deg": math.degrees(target.pointing_error),
        "clamped": bool(target.clamped),
        "pan_rad": target.pan,
        "tilt_rad": target.tilt,
    }
    if joints is not None:
        out["pan_ticks"] = joints[0].to_ticks(target.pan)
        out["tilt_ticks"] = joints[1].to_ticks(target.tilt)
    return out


def _human(result: dict[str, Any]) -> str:
    line = (
        f"pan {result['pan_deg']:.3f}°  tilt {result['tilt_deg']:.3f}°  "
        f"roll residual {result['roll_residual_deg']:.3f}°"
    )
    if "pan_ticks" in result:
        line += f"  ticks {result['pan_ticks']}/{result['tilt_ticks']}"
    if result["clamped"]:
        line += f"  (clamped: beyond the limits, pointing error {result['pointing_error_deg']:.3f}°)"
    if "azimuth_deg" in result:
        line += (
            f"\n  azimuth {result['azimuth_deg']:.3f}°  elevation {result['elevation_deg']:.3f}°  "
            f"range {result['range_m']:.1f} m"
        )
    return line


def _solve(args: argparse.Namespace) -> int:
    from pantilt.cli import UsageError
    from pantilt.quaternion import Quaternion
    from pantilt.targets import DirectionTarget, OrientationTarget, PointTarget, solve_target

    check_altitude_flag(args)
    if (args.seen_at is None) != (args.pixel is None):
        raise UsageError("--pixel and --seen-at go together: the pixel, and the rig's pan and tilt when it was seen")
    geometry, config = _geometry(args)
    camera = _camera(config)
    joints = (config.pan.joint(), config.tilt.joint()) if config is not None else None
    current = (0.0, 0.0)
    if args.current is not None:
        pan, tilt = finite_floats(args.current, "--current")
        current = (math.radians(pan), math.radians(tilt))
    if args.stdin:
        return _stream(sys.stdin, sys.stdout, geometry, joints, current, args.strict, camera)

    target: Target
    if args.quat is not None:
        w, x, y, z = finite_floats(args.quat, "--quat")
        try:
            target = OrientationTarget(Quaternion(w, x, y, z).as_orientation("--quat"))
        except InputError as exc:
            raise UsageError(str(exc)) from None
    elif args.ypr is not None:
        yaw, pitch, roll = (math.radians(v) for v in finite_floats(args.ypr, "--ypr"))
        target = OrientationTarget(Quaternion.from_euler(yaw, pitch, roll))
    elif args.dir is not None:
        vx, vy, vz = finite_floats(args.dir, "--dir")
        if not math.hypot(vx, vy, vz) > 1e-12:
            raise UsageError("--dir: a zero vector gives no direction")
        target = DirectionTarget((vx, vy, vz))
    elif args.geo is not None:
        target = geo_target(args)
    elif args.pixel is not None:
        target = _pixel_target(args, geometry, camera)
    else:
        px, py, pz = finite_floats(args.point, "--point")
        target = PointTarget((px, py, pz))
    result = _result(solve_target(geometry, target, current=current, strict=args.strict), joints)
    result.update(geo_extra(geometry, target))
    if args.pixel is not None:
        result.update(_seen(target))
    print(json.dumps(result) if args.json else _human(result))
    return 0


def _camera(config: RigConfig | None) -> Intrinsics | None:
    from pantilt.config import default_config

    chosen = config or default_config()
    return chosen.camera.intrinsics if chosen.camera is not None else None


def _pixel_target(args: argparse.Namespace, geometry: PanTiltGeometry, camera: Intrinsics | None) -> Target:
    from pantilt.cli import UsageError
    from pantilt.vision import Detection
    from pantilt.vision.tracker import aim_target

    if camera is None:
        raise UsageError("--pixel needs the camera's intrinsics: a config (--config) with a [camera] table")
    u, v = finite_floats(args.pixel, "--pixel")
    pan, tilt = (math.radians(a) for a in finite_floats(args.seen_at, "--seen-at"))
    try:
        camera.normalize(u, v, what="--pixel")
        return aim_target(Detection((u, v)), camera, geometry, pan, tilt)
    except InputError as exc:
        raise UsageError(str(exc)) from None


def _seen(target: Target) -> dict[str, Any]:
    """What a pixel was seen as, for the answer: ``seen_dir`` (a world direction) or ``seen_point`` (metres)."""
    return {f"seen_{key}": value for key, value in target.to_data().items()}


def _stream_target(line: str, geometry: PanTiltGeometry, camera: Intrinsics | None) -> tuple[Target, dict[str, Any]]:
    """A stream line's target and what to add to its answer; a detection line is aimed at through its
    ``seen_at_deg`` (no rig here)."""
    from pantilt.targets import parse_stream_line
    from pantilt.vision import Detection
    from pantilt.vision.tracker import aim_target

    item = parse_stream_line(line, camera=camera)
    if not isinstance(item, Detection):
        return item, {}
    if item.lost:
        raise InputError("a lost line has nothing to solve (solve has no tracker): give a pixel or a bbox")
    if item.seen_at is None or camera is None:
        raise InputError(
            'a detection line needs "seen_at_deg": [pan, tilt] here: without a rig there is no pose history to '
            "see it from"
        )
    target = aim_target(item, camera, geometry, *item.seen_at)
    return target, _seen(target)


def _stream(
    lines: TextIO,
    out: TextIO,
    geometry: PanTiltGeometry,
    joints: tuple[Joint, Joint] | None,
    current: tuple[float, float],
    strict: bool,
    camera: Intrinsics | None = None,
) -> int:
    """One JSON line out per target line in (:func:`pantilt.targets.target_lines`), each with its ``line``;
    continuity carried from each solved line to the next."""
    from pantilt.targets import solve_target, target_lines

    failed = 0
    for number, line in target_lines(lines):
        try:
            target, seen = _stream_target(line, geometry, camera)
            solved = solve_target(geometry, target, current=current, strict=strict)
            record = {"line": number, **_result(solved, joints), **geo_extra(geometry, target), **seen}
        except ValueError as exc:  # InputError and its leaves (UnreachableTarget, JointLimitError)
            failed += 1
            print(json.dumps({"line": number, "error": f"line {number}: {exc}"}), file=out, flush=True)
            continue
        current = (solved.pan, solved.tilt)
        print(json.dumps(record), file=out, flush=True)
    return 1 if failed else 0
