"""Rig subcommands: ``status``, ``aim``, ``look-at``, ``point``, ``preset``, ``nudge``, ``park``, ``torque``,
``track``, ``calibrate``.

Each builds one :class:`~pantilt.controller.PanTiltController` from ``--config FILE`` (without one: the built-in
simulated rig, and the command says "dry run: emulated servos" on stderr, so that ``--json`` output on stdout stays
clean), calls it, and prints the state. Commands that move wait for arrival, then print the final state; those
that go to one target take ``--duration S`` for a timed move (both axes arrive together in exactly S seconds,
refused with the shortest possible when the speed and acceleration limits cannot). Angles on the command line
are in degrees; distances in metres.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any

from pantilt.cli._common import (
    add_altitude_arg,
    add_config_arg,
    add_geo_args,
    add_json_arg,
    check_altitude_flag,
    finite_floats,
    geo_extra,
    geo_target,
)
from pantilt.errors import InputError

if TYPE_CHECKING:
    from pantilt.controller import PanTiltController, RigState


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    def command(
        name: str, help_text: str, handler: Any, *, json_flag: bool = True, waits: bool = True
    ) -> argparse.ArgumentParser:
        p = sub.add_parser(name, help=help_text, description=help_text)
        add_config_arg(p)
        if json_flag:
            add_json_arg(p)
        # Only the commands that wait for an arrival offer --timeout; the others accept it (older scripts pass
        # it) but do not show it, since there is nothing for it to bound.
        p.add_argument(
            "--timeout",
            type=_positive_seconds,
            default=None,
            metavar="S",
            help="give up waiting for arrival after S seconds" if waits else argparse.SUPPRESS,
        )
        p.set_defaults(handler=handler)
        return p

    command("status", "print the rig's present state (and whether torque is on)", _status, waits=False)

    p = command("aim", "aim the camera: an orientation, yaw/pitch/roll or pan/tilt joint angles", _aim)
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--quat", nargs=4, metavar=("W", "X", "Y", "Z"), help="world orientation, scalar first")
    g.add_argument("--ypr", nargs=3, metavar=("YAW", "PITCH", "ROLL"), help="intrinsic Z-Y'-X'' Euler, degrees")
    g.add_argument("--pan", metavar="DEG", help="pan joint angle in degrees (with --tilt)")
    p.add_argument("--tilt", metavar="DEG", help="tilt joint angle in degrees (with --pan)")
    _add_strict(p)
    _add_duration(p)

    p = command(
        "look-at",
        "aim the optical axis through a world point (metres), or a place on the globe (--geo)",
        _look_at,
    )
    p.usage = (
        "pantilt look-at [-h] [--config FILE] [--json] [--timeout S] [--strict] "
        "(X Y Z | --geo LAT LON H [--altitude {ellipsoid,msl,relative}])"
    )
    _add_xyz(p, "the point in metres, world frame (or give --geo)", optional=True)
    add_geo_args(p, p)
    _add_strict(p)
    _add_duration(p)

    p = command("point", "aim the boresight along a world direction", _point)
    _add_xyz(p, "the direction, world frame (any length but zero)")
    _add_strict(p)
    _add_duration(p)

    p = command("preset", "go to a named preset of the rig config", _preset)
    p.add_argument("name", help="preset name ([presets.NAME] in the config)")
    _add_duration(p)

    p = command(
        "nudge",
        "move by joint angles relative to the last goal (degrees; positive pan turns left, positive tilt raises)",
        _nudge,
    )
    p.add_argument("--pan", metavar="DEG", default=None, help="pan by this many degrees")
    p.add_argument("--tilt", metavar="DEG", default=None, help="tilt by this many degrees")
    _add_strict(p)
    _add_duration(p)

    command("park", "go to the park pose and wait", _park)

    p = command("torque", "turn both servos' torque on or off", _torque, waits=False)
    p.add_argument("state", choices=("on", "off"))

    p = command(
        "track",
        "follow JSON-line targets from stdin ({\"quat\":[w,x,y,z]}, {\"ypr_deg\":[...]}, {\"dir\":[...]}, "
        "{\"point\":[...]}, {\"pan_deg\":..,\"tilt_deg\":..}, {\"geo\":[lat,lon,h]}), or a detector's "
        "{\"pixel\":[u,v]} / {\"bbox\":[x,y,w,h]} / {\"lost\":true} lines (with \"t\" or \"age_s\", \"range_m\", "
        "\"id\"; needs [camera]), followed with prediction; a bad line gets an {\"error\": ...} line",
        _track,
    )
    p.add_argument(
        "--rate", type=_positive_rate, default=None, metavar="HZ", help="at most this many targets a second"
    )

    p = command(
        "calibrate",
        "set home here: the present positions become the zero offsets, written back into the config file; or "
        "record a sighting of a landmark (--landmark), or fit the site's heading from the sightings "
        "(--solve-heading)",
        _calibrate,
        waits=False,
    )
    p.add_argument("--yes", action="store_true", help="write without asking")
    how = p.add_mutually_exclusive_group()
    how.add_argument(
        "--landmark",
        nargs=4,
        metavar=("NAME", "LAT", "LON", "H"),
        help="record the present joint angles as a sighting of the place LAT LON (WGS84 degrees) H (metres) into "
        "[landmarks.NAME]: aim the camera at it first",
    )
    how.add_argument(
        "--solve-heading",
        action="store_true",
        help="fit [site] heading_deg to the [landmarks] sightings (two or more; level_deg too from three), print "
        "each sighting's residual, and write the result",
    )
    add_altitude_arg(p, "--landmark's H")
    p.add_argument(
        "--heading-only",
        action="store_true",
        help="with --solve-heading: keep level_deg as it is, whatever the number of sightings",
    )
    p.add_argument(
        "--max-residual-deg",
        type=_positive_degrees,
        default=None,
        metavar="DEG",
        help="with --solve-heading: a sighting further off than this disagrees (default 0.5)",
    )


# --------------------------------------------------------------------------- helpers


def _add_xyz(p: argparse.ArgumentParser, meaning: str, *, optional: bool = False) -> None:
    # Three positionals, not one with nargs=3: argparse would print "X Y Z X Y Z X Y Z" for a metavar string, and
    # fails on a tuple metavar for a positional when one is missing. Optional ones (look-at, which also takes
    # --geo) are checked by the handler.
    for axis in "XYZ":
        p.add_argument(axis.lower(), metavar=axis, nargs="?" if optional else None, help=f"{axis.lower()} of {meaning}")


def _add_strict(p: argparse.ArgumentParser) -> None:
    p.add_argument("--strict", action="store_true", help="refuse a target beyond the limits instead of clamping")


def _add_duration(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--duration",
        type=_positive_seconds,
        default=None,
        metavar="S",
        help="a timed move: both axes arrive together in exactly S seconds (refused, with the shortest possible, "
        "when the speed and acceleration limits cannot)",
    )


def _positive_number(text: str, what: str) -> float:
    """An argparse type: a finite number > 0 (checked while parsing, so a bad value never reaches the rig)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of {what}") from None
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f"{text!r} must be a finite number of {what} > 0")
    return value


def _positive_seconds(text: str) -> float:
    return _positive_number(text, "seconds")


def _positive_rate(text: str) -> float:
    return _positive_number(text, "hertz")


def _positive_degrees(text: str) -> float:
    return _positive_number(text, "degrees")


def _controller(args: argparse.Namespace, *, torque: bool | None = True) -> PanTiltController:
    """A connected controller. ``torque``: True turns it on (commands that move), False leaves it off
    (calibrate: nothing may pull the servos), None leaves each servo as found (status, torque)."""
    from pantilt.controller import PanTiltController

    controller = PanTiltController.from_config_file(args.config) if args.config else PanTiltController.simulated()
    if controller.dry_run:
        print("dry run: emulated servos" + ("" if args.config else " (built-in simulated rig)"), file=sys.stderr)
    controller.connect(torque=torque)  # a failure closes what it opened
    return controller


def _print_state(args: argparse.Namespace, state: RigState, extra: dict[str, Any] | None = None) -> None:
    data = state.as_dict()
    if extra:
        data.update(extra)
    if args.json:
        print(json.dumps(data), flush=True)
        return
    flags = "moving" if data["moving"] else ("in position" if data["in_position"] else "stopped")
    line = (
        f"pan {data['pan_deg']:8.3f}°  tilt {data['tilt_deg']:8.3f}°  "
        f"(goal {data['goal_pan_deg']:.3f}°, {data['goal_tilt_deg']:.3f}°)  {flags}"
    )
    if extra and extra.get("clamped"):
        line += f"  clamped: {extra['pointing_error_deg']:.3f}° short of the target"
    if extra and "azimuth_deg" in extra:
        line += (
            f"\n  place: azimuth {extra['azimuth_deg']:.3f}°, elevation {extra['elevation_deg']:.3f}°, "
            f"range {extra['range_m']:.1f} m"
        )
    temps = ", ".join(f"{axis} {t:.0f} °C" for axis, t in data["temperature_c"].items())
    volts = ", ".join(f"{axis} {v:.1f} V" for axis, v in data["voltage_v"].items())
    errors = {axis: e for axis, e in data["hardware_error"].items() if e}
    print(line, flush=True)
    print(f"  temperature {temps}; voltage {volts}" + (f"; HARDWARE ERROR {errors}" if errors else ""))


def _move_extra(result: Any) -> dict[str, Any]:
    return {
        "clamped": bool(result.clamped),
        "pointing_error_deg": math.degrees(result.pointing_error),
        "roll_residual_deg": math.degrees(result.target.roll_residual),
        "move_time_s": result.duration_s,
    }


def _run_move(args: argparse.Namespace, move: Any, more: dict[str, Any] | None = None) -> int:
    """Connect, validate-and-move (``move(controller)`` returns a MoveResult), wait, print (with ``more``, which
    ``move`` may fill), close."""
    with _controller(args) as rig, rig.signal_guard():
        result = move(rig)
        state = rig.wait(timeout=args.timeout)
        _print_state(args, state, {**_move_extra(result), **(more or {})})
    return 0


# --------------------------------------------------------------------------- handlers


def _torque_words(torque: dict[str, bool], rig: PanTiltController) -> str:
    if len(set(torque.values())) == 1:
        state = "on" if next(iter(torque.values())) else "off"
        return f"torque {state} (both servos)"
    return "torque " + ", ".join(f"{'on' if on else 'off'} ({axis})" for axis, on in torque.items())


def _torque_keys(torque: dict[str, bool]) -> dict[str, Any]:
    """The JSON keys of torque, the same in every command: ``torque`` (every servo's torque on) and ``torque_on``
    (each servo's, by axis)."""
    return {"torque": all(torque.values()), "torque_on": dict(torque)}


def _status(args: argparse.Namespace) -> int:
    with _controller(args, torque=None) as rig:
        torque = rig.torque()
        _print_state(args, rig.state(), _torque_keys(torque))
        if not args.json:
            print(f"  {_torque_words(torque, rig)}")
    return 0


def _aim(args: argparse.Namespace) -> int:
    from pantilt.cli import UsageError

    if args.tilt is not None and args.pan is None:
        raise UsageError("--tilt goes with --pan (joint angles in degrees), not with --quat or --ypr")
    if args.quat is not None:
        from pantilt.quaternion import Quaternion

        w, x, y, z = finite_floats(args.quat, "--quat")
        try:
            q = Quaternion(w, x, y, z).as_orientation("--quat")
        except InputError as exc:
            raise UsageError(str(exc)) from None
        return _run_move(args, lambda rig: rig.aim(q, strict=args.strict, duration=args.duration))
    if args.ypr is not None:
        yaw, pitch, roll = (math.radians(v) for v in finite_floats(args.ypr, "--ypr"))
        return _run_move(
            args, lambda rig: rig.aim_ypr(yaw, pitch, roll, strict=args.strict, duration=args.duration)
        )
    if args.tilt is None:
        raise UsageError("--pan needs --tilt (both in degrees)")
    pan, tilt = (math.radians(v) for v in finite_floats([args.pan, args.tilt], "--pan/--tilt"))
    return _run_move(args, lambda rig: rig.move_joints(pan, tilt, strict=args.strict, duration=args.duration))


def _look_at(args: argparse.Namespace) -> int:
    from pantilt.cli import UsageError

    check_altitude_flag(args)
    given = [v for v in (args.x, args.y, args.z) if v is not None]
    if args.geo is not None:
        if given:
            raise UsageError("look-at takes X Y Z or --geo LAT LON H, not both")
        target = geo_target(args)

        def to_place(rig: PanTiltController) -> Any:
            place = (target.lat, target.lon, target.height)
            result = rig.look_at_geo(*place, altitude=target.altitude, strict=args.strict, duration=args.duration)
            extra.update(geo_extra(rig.geometry, target))
            return result

        extra: dict[str, Any] = {}
        return _run_move(args, to_place, extra)
    if len(given) != 3:
        # As argparse says it for the other commands' positionals.
        missing = ", ".join(axis for axis, v in zip("XYZ", (args.x, args.y, args.z), strict=True) if v is None)
        raise UsageError(
            f"the following arguments are required: {missing} (a world point X Y Z in metres, or --geo LAT LON H)"
        )
    point = finite_floats(given, "look-at X Y Z")
    return _run_move(args, lambda rig: rig.look_at(point, strict=args.strict, duration=args.duration))


def _point(args: argparse.Namespace) -> int:
    from pantilt.cli import UsageError

    direction = finite_floats([args.x, args.y, args.z], "point X Y Z")
    if math.hypot(*direction) < 1e-12:
        raise UsageError("point X Y Z: a zero vector has no direction")
    return _run_move(args, lambda rig: rig.point(direction, strict=args.strict, duration=args.duration))


def _preset(args: argparse.Namespace) -> int:
    from pantilt.cli import UsageError
    from pantilt.config import default_config, load_config

    config = load_config(args.config) if args.config else default_config()
    if args.name not in config.presets:
        known = ", ".join(sorted(config.presets)) or "none"
        raise UsageError(f"no preset {args.name!r} in {config.source} (presets: {known})")
    return _run_move(args, lambda rig: rig.goto_preset(args.name, duration=args.duration))


def _nudge(args: argparse.Namespace) -> int:
    from pantilt.cli import UsageError

    if args.pan is None and args.tilt is None:
        raise UsageError("give --pan DEG and/or --tilt DEG (relative joint angles in degrees)")
    given = [v if v is not None else 0.0 for v in (args.pan, args.tilt)]
    dpan, dtilt = (math.radians(v) for v in finite_floats(given, "--pan/--tilt"))

    return _run_move(args, lambda rig: rig.nudge(dpan, dtilt, strict=args.strict, duration=args.duration))


def _park(args: argparse.Namespace) -> int:
    with _controller(args) as rig, rig.signal_guard():
        result = rig.park(timeout=args.timeout)
        state = result.state if result.state is not None else rig.state()
        _print_state(args, state, _move_extra(result))
    return 0


def _torque(args: argparse.Namespace) -> int:
    with _controller(args, torque=None) as rig:
        rig.set_torque(args.state == "on")
        torque = rig.torque()  # read back: what the servos say, not what was asked
        _print_state(args, rig.state(), _torque_keys(torque))
        if not args.json:
            ids = ", ".join(f"{a} servo {i}" for a, i in (("pan", rig.config.pan.id), ("tilt", rig.config.tilt.id)))
            after = "the rig can be turned by hand" if not any(torque.values()) else "the servos hold their goals"
            print(f"{_torque_words(torque, rig)}: {ids}; {after}")
    return 0


def _track(args: argparse.Namespace) -> int:
    from pantilt.targets import parse_stream_line, target_lines
    from pantilt.vision import Detection
    from pantilt.vision.tracker import Observation, Tracker, describe_observation

    errors = 0
    line_of: list[int] = []  # the input line of each target handed to the controller, by its index
    seen: list[Observation | None] = []  # what the tracker made of it (None: a target line)
    tracker: Tracker | None = None

    def targets(rig: PanTiltController) -> Iterator[Any]:
        nonlocal errors, tracker
        previous = rig.goal
        camera = rig.config.camera.intrinsics if rig.config.camera is not None else None
        rig.loop.cycle()  # one state read: the pose history the first detection is seen through
        for number, line in target_lines(sys.stdin):
            try:
                item = parse_stream_line(line, camera=camera)
                if isinstance(item, Detection):
                    latest = rig.loop.latest_state()
                    if latest is None or rig.clock.now() - latest.time_s > rig.loop.period:
                        # No cycle ran meanwhile (nothing followed yet, or only refused lines): the history is
                        # brought up to now, so that a frame of a rig at rest is seen from where it rests.
                        rig.loop.cycle()
                    # The lead: the loop's actuation lag, about one control period from a goal written to the
                    # servos there (tools/benchmarks/vision.py measures it; the period as track() paces it).
                    tracker = tracker or Tracker.of_config(
                        rig.config, rig.geometry, rig.pose_at, lead_s=rig.loop.period
                    )
                    observation = tracker.observe(item, rig.clock.now())
                    if tracker.state(rig.clock.now()) == "waiting":  # a lost line before any detection
                        raise InputError("nothing to follow yet: a lost line before any detection")
                    given: Any = tracker
                else:
                    # Solved here, with continuity from the last target, so that a line that parses but cannot
                    # be solved (a point at the optical centre) gets its error line instead of ending the stream
                    # inside the controller; the controller takes the solved JointTarget as it is.
                    solution = item.solve(rig.geometry, current=previous)
                    previous = (float(solution.pan), float(solution.tilt))
                    observation, given = None, solution
            except ValueError as exc:
                errors += 1
                if args.json:
                    print(json.dumps({"line": number, "error": f"line {number}: {exc}"}), flush=True)
                else:
                    print(f"pantilt track: line {number}: {exc}", file=sys.stderr, flush=True)
                continue
            line_of.append(number)
            seen.append(observation)
            yield given

    with _controller(args) as rig, rig.signal_guard():
        # The pose history needs the state read every cycle when pixels may come (a frame is seen from there).
        every = 1 if args.json or rig.config.camera is not None else 0
        for step in rig.track(targets(rig), rate_hz=args.rate, state_every=every):
            if args.json:
                extra = {
                    "line": line_of[step.index],
                    "index": step.index,
                    "target_pan_deg": math.degrees(step.solution.pan),
                    "target_tilt_deg": math.degrees(step.solution.tilt),
                    "goal_pan_deg": math.degrees(step.goal[0]),
                    "goal_tilt_deg": math.degrees(step.goal[1]),
                    "clamped": bool(step.solution.clamped),
                    "pointing_error_deg": math.degrees(step.solution.pointing_error),
                }
                observation = seen[step.index]
                if observation is not None:
                    extra.update(describe_observation(observation))
                data: dict[str, Any] = step.state.as_dict() if step.state is not None else {"dry_run": rig.dry_run}
                data.update(extra)
                print(json.dumps(data), flush=True)
        state = rig.wait(timeout=args.timeout)
        if not args.json:
            _print_state(args, state)
    # As `solve --stdin`: every line was answered; the status says whether some were refused.
    return 1 if errors else 0


def _calibrate(args: argparse.Namespace) -> int:
    from pantilt.cli import UsageError

    if args.altitude is not None and args.landmark is None:
        raise UsageError("--altitude goes with --landmark (it is the datum of the landmark's height)")
    if (args.heading_only or args.max_residual_deg is not None) and not args.solve_heading:
        flag = "--heading-only" if args.heading_only else "--max-residual-deg"
        raise UsageError(f"{flag} goes with --solve-heading")
    if not args.config:
        what = "the zero offsets"
        if args.landmark is not None:
            what = "a sighting"
        elif args.solve_heading:
            what = "the fitted heading"
        raise UsageError(f"calibrate writes {what} into a rig config file: give --config FILE")
    from pantilt.config import load_config, write_zero_offsets

    config = load_config(args.config)
    if args.solve_heading:
        from pantilt.cli._landmarks import solve_heading

        return solve_heading(args, config)
    if not args.yes and not sys.stdin.isatty():
        raise UsageError(
            f"calibrate asks before it writes into {config.source}, and stdin is not a terminal to answer on: "
            "pass --yes to write without asking"
        )
    if args.landmark is not None:
        from pantilt.cli._landmarks import record_landmark

        return record_landmark(args, config, lambda: _controller(args, torque=None))
    # Torque stays off: nothing may pull a servo from where the user put it (even outside the old limits).
    with _controller(args, torque=False) as rig:
        ticks = rig.present_ticks()
        pan_ticks, tilt_ticks = ticks["pan"], ticks["tilt"]
        if not args.yes:
            answer = input(f"write pan zero_ticks = {pan_ticks}, tilt zero_ticks = {tilt_ticks} "
                           f"into {config.source}? [y/N] ")
            if answer.strip().lower() not in ("y", "yes"):
                print("nothing written", file=sys.stderr)
                return 1
        write_zero_offsets(args.config, pan_ticks, tilt_ticks)
    result = {"file": str(args.config), "pan_zero_ticks": pan_ticks, "tilt_zero_ticks": tilt_ticks}
    if args.json:
        print(json.dumps(result))
    else:
        print(f"wrote pan zero_ticks = {pan_ticks}, tilt zero_ticks = {tilt_ticks} into {args.config}")
    return 0
