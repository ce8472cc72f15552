"""``pantilt play``: run a script of targets on the configured rig, and write a trace; and the run that ``play``,
``sim`` and ``tour`` share.

The script format, its checks, the planning and the runner are :mod:`pantilt.scenario`; this module parses the
arguments, connects the rig of ``--config`` (without one: the built-in simulated rig, a dry run, and it says so),
writes the trace (CSV or JSON lines) and the plot, runs ``--on-arrive`` after each move, and prints the summary.
``pantilt sim`` is this same run on the emulated rig (:mod:`pantilt.cli.sim`); ``pantilt tour`` the same on a
config's tour (:mod:`pantilt.cli.tour`).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

from pantilt.cli._common import add_config_arg, add_json_arg, finite_floats
from pantilt.errors import PantiltError

if TYPE_CHECKING:
    from pantilt.config import RigConfig
    from pantilt.scenario import Arrival, Runner, Script, Summary

SCRIPT_HELP = """\
script: JSON lines, one step each; blank lines and lines starting with # are skipped.
  a target, in the forms of `pantilt solve --stdin` (world frame, degrees, metres):
    {"quat": [w, x, y, z]}          orientation, scalar first
    {"ypr_deg": [yaw, pitch, roll]} intrinsic Z-Y'-X'' Euler angles
    {"dir": [x, y, z]}              boresight direction (any length but zero)
    {"point": [x, y, z]}            look at a point (the camera offset included)
    {"pan_deg": P, "tilt_deg": T}   joint angles
    {"geo": [lat, lon, h]}          a place (WGS84 degrees, metres; "altitude": "msl" or "relative"; needs [site])
  ("quat_xyzw" and "pan_rad" + "tilt_rad" too; the trace shows them as quat and pan_deg + tilt_deg)
  or {"preset": "NAME"} (a preset of the config) or {"park": true} (the park pose).
  A line without "t_s" is a move: the rig goes there and arrives; then
    "hold_s": S                     dwells S seconds (default 0)
    "speed": X                      moves at X times the max speed and acceleration (0 < X <= 1)
  Consecutive lines with "t_s" are the keyframes of a tracked section: the rig first moves to the first
  one, then passes through every keyframe at its time ("t_s", seconds, increasing; counted from the
  section's first line), along a path in joint space: a cubic spline through the keyframes, with
  continuous velocity and acceleration, at rest at the section's ends. Never a slerp of orientations:
  two axes cannot roll. On a keyframe,
    "path": "great_circle"          the boresight turns along the great circle to the next keyframe
                                    (at rest at both); "path": "joint" is the default
  A section that needs more than the axes' max speed or acceleration, or swings past a limit, is
  refused before anything moves, naming its lines. Presets and park are moves only.
    "label": "TEXT"                 names the step in the progress lines
  On a move with a hold_s, the rig can ride a vehicle meanwhile (a world-frame target held while the base turns,
  as a MAVLink autopilot's earth-frame lock does; the trace's phase is "vehicle"):
    "vehicle": {"ypr_deg": [Y, P, R], "rates_dps": [dY, dP, dR]}   the base's attitude and how fast it changes
  {"follow": {"points": [[t_s, x, y, z], ...]}} (or "dirs": world directions) is a step of its own: an
  object moving in the world (linear between its samples) that a synthetic camera (the config's [camera])
  sees through the rig's pose at each frame, "fps" (15) a second, "latency_s" (0.1) late, with "noise_px"
  (0) and "dropout" (0) from "seed" (0); the image tracker follows it in closed loop (phase "follow", the
  pointing error against where the object truly is). {"follow": {"replay": "FILE"}} replays a detector's
  recorded lines ({"pixel": ...}, {"bbox": ...}, {"lost": true}, each with its capture time "t") at their
  times, "latency_s" (0) late; a target on the line (pan_deg + tilt_deg, ...) is where the rig goes first.
  A bad line (malformed JSON, NaN, wrong counts, a zero vector or quaternion, an unknown key or preset,
  t_s not increasing) stops the command with its line number, exit status 2, before anything moves.
"""

TRACE_HELP = """\
trace columns: time_s, line, phase (move, hold, track, follow, vehicle), target, goal_pan_deg, goal_tilt_deg,
pan_deg, tilt_deg, pointing_error_deg, moving. CSV for FILE.csv, JSON lines for FILE.jsonl or FILE.json.
--plot needs matplotlib: pip install 'pantilt[plot]'.
--on-arrive CMD runs CMD through the shell after each move has arrived (settled), before its hold, with
PANTILT_LINE, PANTILT_COUNT, PANTILT_PAN_DEG, PANTILT_TILT_DEG, PANTILT_TARGET (JSON) and PANTILT_LABEL in
its environment; a non-zero exit status, or --on-arrive-timeout S (default 60) passing, stops the run
(exit status 1) with the command's stderr and the line.
"""

EPILOG = (
    SCRIPT_HELP
    + """
examples:
  pantilt play moves.jsonl --config my-rig.toml --trace run.csv
  pantilt play timelapse.jsonl --config my-rig.toml --on-arrive 'gphoto2 --capture-image'
  pantilt play --demo                            the built-in demo on the built-in simulated rig

"""
    + TRACE_HELP
)

_TRACE_COLUMNS = (
    "time_s",
    "line",
    "phase",
    "target",
    "goal_pan_deg",
    "goal_tilt_deg",
    "pan_deg",
    "tilt_deg",
    "pointing_error_deg",
    "moving",
)
_PLOT_SUFFIXES = (".png", ".svg", ".pdf")
_INSTALL_PLOT = "pip install 'pantilt[plot]'"
DEFAULT_ON_ARRIVE_TIMEOUT_S = 60.0
_MAX_ON_ARRIVE_TIMEOUT_S = 86400.0


class OnArriveFailed(PantiltError, RuntimeError):
    """An ``--on-arrive`` command failed (a non-zero exit status, or its timeout): the run stops there."""


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    text = "run a script of targets (or the built-in demo) on the configured rig and write a trace"
    p = sub.add_parser(
        "play",
        help=text,
        description=text + " (without --config: the built-in simulated rig, a dry run)",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_script_args(p)
    add_config_arg(p)
    add_run_args(p)
    p.set_defaults(handler=_play)


def add_script_args(p: argparse.ArgumentParser) -> None:
    """SCRIPT and --demo (``play`` and ``sim``)."""
    p.add_argument("script", nargs="?", metavar="SCRIPT", help="JSON-lines script ('-' for stdin); default: --demo")
    p.add_argument(
        "--demo",
        action="store_true",
        help="the built-in demo: presets, a look-at sweep across a room, a pass over the zenith, a tracked circle",
    )


def add_run_args(p: argparse.ArgumentParser) -> None:
    """The flags of a run (``play``, ``sim``, ``tour``): the trace, the plot, JSON, --on-arrive."""
    p.add_argument("--trace", metavar="FILE", help="write the sampled trace: FILE.csv, FILE.jsonl or FILE.json")
    p.add_argument("--plot", metavar="FILE.png", help="plot joint angles and pointing error (needs matplotlib)")
    add_json_arg(p)
    p.add_argument(
        "--on-arrive",
        metavar="CMD",
        help="run CMD through the shell after each move has arrived (a shot of a timelapse); a failure stops the run",
    )
    p.add_argument(
        "--on-arrive-timeout",
        metavar="S",
        help=f"give the --on-arrive command S seconds (default {DEFAULT_ON_ARRIVE_TIMEOUT_S:g}) before it is killed",
    )


def check_run_args(args: argparse.Namespace) -> None:
    """Every flag of a run checked before the rig (or anything slow) is touched: UsageError (exit 2)."""
    from pantilt.cli import UsageError

    _Trace.check(args.trace)
    _check_plot_args(args.plot)
    if args.on_arrive is not None and not args.on_arrive.strip():
        raise UsageError("--on-arrive: give a command to run (an empty one would do nothing)")
    if args.on_arrive_timeout is None:
        args.on_arrive_timeout_s = DEFAULT_ON_ARRIVE_TIMEOUT_S
        return
    if args.on_arrive is None:
        raise UsageError("--on-arrive-timeout goes with --on-arrive CMD")
    (timeout,) = finite_floats([args.on_arrive_timeout], "--on-arrive-timeout")
    if not 0.0 < timeout <= _MAX_ON_ARRIVE_TIMEOUT_S:
        raise UsageError(
            f"--on-arrive-timeout: {args.on_arrive_timeout!r} must be seconds > 0 and at most "
            f"{_MAX_ON_ARRIVE_TIMEOUT_S:g}"
        )
    args.on_arrive_timeout_s = timeout


# --------------------------------------------------------------------------- the script


def read_script(path: str) -> list[tuple[int, str]]:
    """The numbered lines of the script at ``path`` (``-``: stdin); UsageError when it cannot be read."""
    from pantilt.cli import UsageError
    from pantilt.scenario import read_script_lines

    if path == "-":
        return read_script_lines(sys.stdin.read())
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise UsageError(f"cannot read the script {path}: {reason}") from None
    return read_script_lines(text)


def script_of(args: argparse.Namespace, config: RigConfig) -> Script:
    """The script of the arguments (SCRIPT or --demo) on ``config``: parsed, and planned once from (0, 0) so that
    a bad line or a section the limits cannot follow exits 2 before the rig is connected. (The runner plans it
    again from where the rig is, before anything moves.)"""
    from pantilt.scenario import demo_script, parse_script, plan

    lines = read_script(args.script) if args.script else demo_script(config)
    script = parse_script(lines, config)
    plan(script, config)
    return script


def script_source(args: argparse.Namespace) -> str:
    """The script's name for a plot title."""
    return "demo" if not args.script else ("stdin" if args.script == "-" else Path(args.script).name)


def _play(args: argparse.Namespace) -> int:
    from pantilt.cli import UsageError
    from pantilt.config import default_config, load_config

    if args.demo and args.script:
        raise UsageError("give a SCRIPT or --demo, not both")
    check_run_args(args)
    config = load_config(args.config) if args.config else default_config()
    script = script_of(args, config)
    return run(args, config, lambda runner: runner.run(script), command="play", title=script_source(args))


# --------------------------------------------------------------------------- the run


def run(
    args: argparse.Namespace,
    config: RigConfig,
    play: Callable[[Runner], Summary],
    *,
    command: str,
    title: str,
    unit: str = "line",
    notes: Sequence[str] = (),
    before: Callable[[], None] | None = None,
    extra: Callable[[], dict[str, Any]] | None = None,
) -> int:
    """Connect the rig of ``config``, let ``play(runner)`` run on it (inside the signal guard: SIGINT and SIGTERM
    stop the rig and apply ``safety.on_exit``), write the trace and the plot, print the summary. ``before()``
    prints the run's heading; ``extra()`` adds keys to the summary; ``notes`` are said about a dry run."""
    from pantilt.controller import PanTiltController
    from pantilt.scenario import Runner

    emulated = config.bus.is_emulated
    what = "the built-in simulated rig" if config.is_builtin else config.source
    if emulated:
        print(f"dry run: emulated servos ({what}; {config.bus.port})", file=sys.stderr)
        for note in notes:
            print(f"dry run: {note}", file=sys.stderr)
    else:
        print(f"rig: {what} ({config.bus.port})", file=sys.stderr)

    def say(text: str) -> None:
        if not args.json:
            print(text, flush=True)

    if before is not None and not args.json:
        before()
    trace = _Trace(args.trace, keep=args.plot is not None)
    on_arrive = None
    if args.on_arrive is not None:
        on_arrive = _OnArrive(args.on_arrive, args.on_arrive_timeout_s, json_output=args.json, say=say, unit=unit)
    wall = time.perf_counter()
    try:
        with PanTiltController(config) as rig, rig.signal_guard():
            runner = Runner(rig, on_sample=lambda s: trace.add(s.as_dict()), say=say, on_arrive=on_arrive, unit=unit)
            stats = play(runner)
    finally:
        trace.close()
    wall = time.perf_counter() - wall
    if args.plot:
        _plot(args.plot, trace.rows, f"pantilt {command} {title}: {what}" + (" (emulated)" if emulated else ""))
    summary = _summary(args, config, stats, trace.count, wall)
    if extra is not None:
        summary.update(extra())
    if args.json:
        print(json.dumps(summary), flush=True)
        return 0
    _print_summary(args, stats, summary, trace.count, wall, emulated, unit)
    return 0


def _summary(args: argparse.Namespace, config: RigConfig, stats: Summary, samples: int, wall: float) -> dict[str, Any]:
    return {
        "dry_run": config.bus.is_emulated,
        "port": config.bus.port,
        "moves": stats.moves,
        "tracked_sections": stats.sections,
        "tracked_targets": stats.tracked,
        "samples": samples,
        "duration_s": round(stats.duration_s, 6),
        "wall_s": round(wall, 6),
        "max_arrival_error_deg": round(stats.max_arrival_error, 6),
        "max_arrival_error_line": stats.arrival_error_line,
        "max_tracking_error_deg": round(stats.max_tracking_error, 6),
        "max_tracking_error_line": stats.tracking_error_line,
        "clamped": stats.clamped,
        "max_speed_dps": {k: round(v, 3) for k, v in stats.max_speed.items()},
        "speed_limit_dps": {"pan": config.pan.max_speed_dps, "tilt": config.tilt.max_speed_dps},
        "longest_pan_move_deg": round(stats.longest_pan_move, 3),
        "long_way_round": stats.long_way_round,
        "long_way_forced_by_limits": stats.forced_long_way,
        "arrivals": stats.arrivals,
        "on_arrive": args.on_arrive,
        "trace": args.trace,
        "plot": args.plot,
    }


def _print_summary(
    args: argparse.Namespace,
    stats: Summary,
    summary: dict[str, Any],
    samples: int,
    wall: float,
    emulated: bool,
    unit: str,
) -> None:
    duration = stats.duration_s
    if emulated:
        ratio = f" ({duration / wall:.1f}× real time)" if wall > 0 else ""
        timing = f"simulated {duration:.2f} s in {wall:.2f} s{ratio}"
    else:
        timing = f"ran {duration:.2f} s"
    arrival_at = f" ({unit} {stats.arrival_error_line})" if stats.arrival_error_line else ""
    tracking_at = f" ({unit} {stats.tracking_error_line})" if stats.tracking_error_line else ""
    limits = summary["speed_limit_dps"]
    speeds = ", ".join(f"{a} {stats.max_speed[a]:.1f}°/s (limit {limits[a]:g})" for a in ("pan", "tilt"))
    long_way = "none" if not stats.long_way_round else f"{stats.long_way_round} (a shorter way was within the limits)"
    if stats.forced_long_way:
        long_way += f"; {stats.forced_long_way} forced by the pan limits"
    print(
        f"summary: {stats.moves} moves, {stats.tracked} tracked targets in {stats.sections} sections, "
        f"{samples} samples\n"
        f"  {timing}\n"
        f"  max pointing error at arrival {stats.max_arrival_error:.3f}°{arrival_at}"
        + (f"; while tracking {stats.max_tracking_error:.3f}°{tracking_at}" if stats.sections else "")
        + (f"; {stats.clamped} targets clamped to the limits" if stats.clamped else "")
        + f"\n  max joint speed seen: {speeds}\n"
        f"  longest pan move {stats.longest_pan_move:.1f}°; long way round: {long_way}"
    )
    if args.on_arrive:
        print(f"  --on-arrive ran {stats.arrivals} times")
    if args.trace:
        print(f"  trace: {args.trace}")
    if args.plot:
        print(f"  plot: {args.plot}")


# --------------------------------------------------------------------------- --on-arrive


class _OnArrive:
    """Runs the ``--on-arrive`` command after an arrival: through the shell, in a session of its own (so that its
    whole process group can be ended), with the arrival in its environment; its output is passed on once it has
    finished (stdout to stderr under --json, so that stdout stays JSON). A failure raises OnArriveFailed."""

    def __init__(
        self, command: str, timeout: float, *, json_output: bool, say: Callable[[str], None], unit: str
    ) -> None:
        self.command = command
        self.timeout = timeout
        self.json_output = json_output
        self.say = say
        self.unit = unit

    def __call__(self, arrival: Arrival) -> None:
        step, state = arrival.step, arrival.state
        pan, tilt = math.degrees(state.pan), math.degrees(state.tilt)
        env = {
            **os.environ,
            "PANTILT_LINE": str(step.line),
            "PANTILT_COUNT": str(arrival.count),
            "PANTILT_PAN_DEG": f"{pan:.6f}",
            "PANTILT_TILT_DEG": f"{tilt:.6f}",
            "PANTILT_TARGET": json.dumps(step.target.to_data(), separators=(",", ":")),
            "PANTILT_LABEL": step.label or "",
        }
        where = f"{self.unit} {step.line} ({step.target.describe()})"
        began = time.perf_counter()
        process = subprocess.Popen(
            self.command,
            shell=True,
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            errors="replace",
            start_new_session=True,
        )
        try:
            out, err = process.communicate(timeout=self.timeout)
        except subprocess.TimeoutExpired:
            _end(process)
            out, err = process.communicate()
            self._pass_on(out, "")
            raise OnArriveFailed(
                f"{where}: the --on-arrive command did not finish within {self.timeout:g} s "
                f"(--on-arrive-timeout): it was killed, and the run stopped there{_stderr_of(err)}"
            ) from None
        finally:
            if process.poll() is None:  # interrupted while it ran (Ctrl-C): it does not outlive the run
                _end(process)
                process.communicate()
        self._pass_on(out, err if process.returncode == 0 else "")
        status = process.returncode
        if status != 0:
            how = (
                f"was killed by {signal.Signals(-status).name}"
                if status < 0 and -status in signal.valid_signals()
                else f"exited with status {status}"
            )
            raise OnArriveFailed(f"{where}: the --on-arrive command {how}, and the run stopped there{_stderr_of(err)}")
        self.say(f"      --on-arrive done in {time.perf_counter() - began:.2f} s")

    def _pass_on(self, out: str, err: str) -> None:
        if out:
            (sys.stderr if self.json_output else sys.stdout).write(out)
        if err:
            sys.stderr.write(err)


def _end(process: subprocess.Popen[str]) -> None:
    """Kill the command's whole process group (the shell and what it started)."""
    try:
        os.killpg(process.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        process.kill()


def _stderr_of(err: str) -> str:
    text = err.strip()
    if not text:
        return " (no stderr)"
    if len(text) > 2000:
        text = "…" + text[-2000:]
    return "; its stderr:\n" + "\n".join("  " + line for line in text.splitlines())


# --------------------------------------------------------------------------- the trace


class _Trace:
    """Trace rows: written to ``path`` as they come (CSV or JSON lines), and kept for a plot when asked."""

    @staticmethod
    def check(path: str | None) -> None:
        """A usage error for a trace file name that says neither CSV nor JSON lines."""
        from pantilt.cli import UsageError

        if path is not None and Path(path).suffix.lower() not in (".csv", ".jsonl", ".json"):
            raise UsageError(f"--trace {path}: give a file ending in .csv, .jsonl or .json")

    def __init__(self, path: str | None, *, keep: bool) -> None:
        self.rows: list[dict[str, Any]] = []
        self.count = 0
        self._keep = keep
        self._file: TextIO | None = None
        self._csv: Any = None
        self.path = path
        if path is None:
            return
        from pantilt.cli import UsageError

        self.check(path)
        suffix = Path(path).suffix.lower()
        try:
            self._file = open(path, "w", encoding="utf-8", newline="")  # noqa: SIM115 - closed in close()
        except OSError as exc:
            raise UsageError(f"--trace {path}: cannot write it: {exc.strerror or exc}") from None
        if suffix == ".csv":
            import csv

            self._csv = csv.writer(self._file)
            self._csv.writerow(_TRACE_COLUMNS)

    def add(self, row: dict[str, Any]) -> None:
        self.count += 1
        if self._keep:
            self.rows.append(row)
        if self._file is None:
            return
        if self._csv is not None:
            values = [row[c] for c in _TRACE_COLUMNS]
            values[3] = json.dumps(row["target"], separators=(",", ":"))
            values[9] = int(row["moving"])
            self._csv.writerow(values)
        else:
            self._file.write(json.dumps(row, separators=(",", ":")) + "\n")

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None


# --------------------------------------------------------------------------- the plot


def _check_plot_args(path: str | None) -> None:
    if path is None:
        return
    from pantilt.cli import UsageError

    if Path(path).suffix.lower() not in _PLOT_SUFFIXES:
        raise UsageError(f"--plot {path}: give a file ending in {', '.join(_PLOT_SUFFIXES)}")
    try:
        import matplotlib  # type: ignore[import-not-found, unused-ignore]  # noqa: F401
    except ImportError:
        raise UsageError(f"--plot needs matplotlib, which is not installed: {_INSTALL_PLOT}") from None


def _plot(path: str, rows: Sequence[dict[str, Any]], title: str) -> None:
    """Pan and tilt (goal dashed, present solid) and the pointing error (log scale) over time."""
    import matplotlib  # type: ignore[import-not-found, unused-ignore]

    matplotlib.use("Agg")  # no display: write the file only
    import matplotlib.pyplot as plt  # type: ignore[import-not-found, unused-ignore]

    t = [r["time_s"] for r in rows]
    fig, (ax_pan, ax_tilt, ax_err) = plt.subplots(3, 1, sharex=True, figsize=(10, 8), constrained_layout=True)
    for ax, name in ((ax_pan, "pan"), (ax_tilt, "tilt")):
        ax.plot(t, [r[f"goal_{name}_deg"] for r in rows], "--", color="0.45", linewidth=1.0, label="goal")
        ax.plot(t, [r[f"{name}_deg"] for r in rows], color="tab:blue", linewidth=1.4, label="present")
        ax.set_ylabel(f"{name} (°)")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize="small")
    floor = 1e-3
    ax_err.semilogy(t, [max(r["pointing_error_deg"], floor) for r in rows], color="tab:red", linewidth=1.0)
    ax_err.set_ylabel("pointing error (°)\nlog, floor 0.001°")
    ax_err.set_xlabel("time (s, the controller's clock)")
    ax_err.grid(True, which="both", alpha=0.3)
    # Shade the tracked stretches, so that transit errors of moves are not mistaken for tracking errors.
    start: float | None = None
    for i, r in enumerate(rows):
        tracking = r["phase"] in ("track", "follow")
        if tracking and start is None:
            start = r["time_s"]
        if start is not None and (not tracking or i == len(rows) - 1):
            for ax in (ax_pan, ax_tilt, ax_err):
                ax.axvspan(start, r["time_s"], color="tab:green", alpha=0.08, linewidth=0)
            start = None
    fig.suptitle(title)
    fig.savefig(path, dpi=110)
    plt.close(fig)
