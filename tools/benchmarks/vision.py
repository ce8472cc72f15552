"""Following what the camera sees (issue 14): pantilt's tracker against the per-axis pixel PID of the popular
Raspberry Pi pan-tilt projects, on the same synthetic scene, on the emulator with wire timing.

**The scene**: an object crossing at 20 °/s in azimuth (5° above the horizon, from 40° right to 40° left), seen by
the built-in rig's camera (1280 × 720, 70° across) at 15 frames a second; each frame is the object projected
through the rig's *true* orientation at its capture instant (the emulated servos' own positions, not the
controller's reading), with 1 px of Gaussian noise, and is delivered 100 ms later (the detector's latency), with
its capture time. The rig starts on the object, at rest; the pointing error (the angle between the boresight,
from the servos' true positions, and the object) is taken every control cycle from 1 s after the start to the end.
One process runs the control cycles at ``control.rate_hz`` in real time and, between them, the camera's events:
both controllers get the same frames at the same instants and drive the same loop (``GoalLimiter``, the servos'
profile), only what they ask of it differs.

- **pantilt**: each frame's pixel → ray → world direction through the pose at its capture time (the loop's
  history), an alpha-beta filter in world direction space, the loop following its prediction to now + one
  control period (``set_path``); and **without prediction**: the last frame's direction as it is.
- **The anchor, a per-axis pixel-error PID** written as PyImageSearch's "pan/tilt face tracking with a Raspberry
  Pi and OpenCV" (2019) does, the model of most such projects: per axis, error = image centre − object centre
  (pixels), ``angle = kP·e + kI·∫e dt + kD·de/dt`` set as the servo angle, run every control cycle on the last
  detection whether or not a new frame came. Its integral starts at the rig's starting angle (so it starts on the
  object too). **Tuned** by a grid search over kP, kI, kD on the same scene, on the emulator with a manual clock
  (deterministic, instant timing), minimising the RMS error; the best gains are then run like pantilt's, in real
  time with wire timing. The row says the gains and how many were tried.
- **A single detection at the image edge with the camera tilted 60°** (the right edge, half-way down: 35° off the
  axis in the image): pantilt's ray through the pose (the final error and the overshoot past the final approach),
  against the per-axis angle approach (pan by −atan(x), tilt by −atan(y), each on its own, executed on the same rig).

Figures in degrees (the scene's rows: the median of 3 runs with different noise, 1 with --quick; the edge rows
one run each, marked "computed" by the report: no spread); the ratio column (anchor / row) is how many times
smaller the row's error is.
"""

from __future__ import annotations

import itertools
import math
import random
from dataclasses import dataclass
from typing import Any

import pantilt  # noqa: F401  (registers dxlsim://)
from benchmarks._timing import Row, fixed, stat_of
from pantilt.controller.loop import Setpoint
from pantilt.targets import JointsTarget
from pantilt.vision import Detection
from pantilt.vision.tracker import Tracker

SECTION = "vision"
DEG = math.pi / 180.0
BAUD = 1_000_000
FPS, LATENCY_S, NOISE_PX, RATE_DPS, ELEVATION_DEG, START_DEG = 15.0, 0.1, 1.0, 20.0, 5.0, -40.0
SETTLE_S = 1.0


def _rig(realtime: bool) -> Any:
    """The built-in rig on the emulator at 1 Mbps: wire timing in real time, or instant timing on a manual clock
    (the tuning runs)."""
    from pantilt.config import default_config, parse_config
    from pantilt.controller import PanTiltController

    data = default_config().to_data()
    timing = "timing=wire" if realtime else "timing=instant&clock=manual"
    data["bus"].update(port=f"dxlsim://?ids=1,2&model=xm430-w350&baud={BAUD}&firmware=46&{timing}", baud=BAUD)
    data["bus"]["return_delay_us"] = 0
    rig = PanTiltController(parse_config(data, source="<bench>"))
    rig.connect()
    return rig


def _true_joints(rig: Any) -> tuple[float, float]:
    """The emulated servos' own positions (rad): the truth the camera sees from."""
    network = rig.bus.serial.network
    out = []
    for servo_id, joint in ((1, rig.config.pan.joint()), (2, rig.config.tilt.joint())):
        servo = network.servo(servo_id)
        servo.update()
        out.append(joint.to_radians(servo.value("Present Position")))
    return out[0], out[1]


def _direction(az: float, el: float) -> tuple[float, float, float]:
    return (math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el))


def _angle(a: tuple[float, float, float], b: Any) -> float:
    b = [float(c) for c in b]
    cross = (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])
    return math.atan2(math.sqrt(sum(c * c for c in cross)), sum(x * y for x, y in zip(a, b, strict=True)))


@dataclass
class PixelPID:
    """One axis of the anchor, as PyImageSearch's ``pid.py``: ``update(error)`` → kP·e + kI·∫e dt + kD·de/dt,
    with the clock's time between calls. The output is the servo angle (degrees)."""

    kp: float
    ki: float
    kd: float
    start_deg: float
    integral: float = 0.0
    previous_error: float = 0.0
    previous_time: float | None = None

    def __post_init__(self) -> None:
        # "initialize()" — the integral term is what holds the angle: started at the rig's angle.
        self.integral = self.start_deg / self.ki if self.ki else 0.0

    def update(self, error: float, now: float) -> float:
        dt = 0.0 if self.previous_time is None else now - self.previous_time
        self.integral += error * dt
        derivative = (error - self.previous_error) / dt if dt > 0 else 0.0
        self.previous_time, self.previous_error = now, error
        return self.kp * error + self.ki * self.integral + self.kd * derivative


def _scene(rig: Any, controller: str, seconds: float, gains: tuple[float, float, float] = (0.0, 0.0, 0.0),
           seed: int = 7) -> list[float]:
    """Run the scene (module docstring) on ``rig`` with ``controller`` ("predict", "plain" or "pid"): the
    pointing errors (rad) of the cycles after :data:`SETTLE_S`."""
    camera = rig.config.camera.intrinsics
    clock, loop, geometry = rig.clock, rig.loop, rig.geometry
    rng = random.Random(seed)
    rig.move_joints(START_DEG * DEG, ELEVATION_DEG * DEG, wait=True, timeout=30.0)
    loop.set(Setpoint("hold", clock.now()), start=False)
    loop.cycle()  # one state read: the pose the first frame is seen from
    start = clock.now()

    def truth(t: float) -> tuple[float, float, float]:
        return _direction((START_DEG + RATE_DPS * (t - start)) * DEG, ELEVATION_DEG * DEG)

    tracker = Tracker(geometry, camera, rig.pose_at, lead_s=loop.period, predict=controller == "predict",
                      lost_after_s=1.0)
    pids = (PixelPID(*gains, START_DEG), PixelPID(*gains, ELEVATION_DEG))
    newest: list[tuple[float, float]] = [(camera.cx, camera.cy)]  # the PID's last box (it starts centred)
    pending: list[tuple[float, float, tuple[float, float]]] = []  # (delivery, capture, pixel)
    next_frame = start
    errors: list[float] = []
    loop.begin()
    first = True
    while clock.now() < start + seconds:
        now = clock.now()
        if controller == "pid":
            u, v = newest[-1]
            pan_deg = pids[0].update(camera.cx - u, now)
            tilt_deg = pids[1].update(camera.cy - v, now)
            pan_deg = max(-180.0, min(180.0, pan_deg))
            tilt_deg = max(-90.0, min(90.0, tilt_deg))
            loop.set(Setpoint("target", now, JointsTarget(pan_deg * DEG, tilt_deg * DEG)), start=False)
        elif first:
            pan, tilt = _true_joints(rig)
            pixel = camera.pixel(geometry.forward(pan, tilt).conjugate().rotate(truth(now)))
            assert pixel is not None
            tracker.observe(Detection(pixel, t=now), now)
            loop.set(Setpoint("path", now, path=tracker), start=False)
        first = False
        cycle = loop.cycle()
        if cycle.error is not None:
            raise cycle.error
        end = cycle.time + loop.period
        while True:  # the camera's events until the next cycle, in order
            due = min([next_frame] + [p[0] for p in pending])
            if due > end:
                break
            clock.sleep(due - clock.now())
            if due == next_frame:
                pan, tilt = _true_joints(rig)
                seen = camera.pixel(geometry.forward(pan, tilt).conjugate().rotate(truth(clock.now())))
                if seen is not None:
                    noisy = (seen[0] + rng.gauss(0.0, NOISE_PX), seen[1] + rng.gauss(0.0, NOISE_PX))
                    if camera.contains(*noisy):
                        pending.append((next_frame + LATENCY_S, clock.now(), noisy))
                next_frame += 1.0 / FPS
            else:
                _, capture, pixel = pending.pop(0)
                newest.append(pixel)
                if controller != "pid":
                    tracker.observe(Detection(pixel, t=capture), clock.now())
        clock.sleep(end - clock.now())
        if clock.now() - start >= SETTLE_S:
            pan, tilt = _true_joints(rig)
            errors.append(_angle(truth(clock.now()), geometry.boresight(pan, tilt)))
    return errors


def _rms(values: list[float]) -> float:
    return math.sqrt(sum(v * v for v in values) / len(values))


def _tune(quick: bool) -> tuple[tuple[float, float, float], float, int]:
    """The PID's best gains on the scene (manual clock): (gains, its RMS in rad, how many were tried)."""
    kps = (0.0, 0.02, 0.05) if quick else (0.0, 0.01, 0.02, 0.04, 0.08)
    kis = (0.2, 0.3, 0.5) if quick else (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.8)
    kds = (0.0,) if quick else (0.0, 0.0005, 0.002)
    best: tuple[float, tuple[float, float, float]] = (math.inf, (0.0, 0.0, 0.0))
    tried = 0
    rig = _rig(realtime=False)
    try:
        for gains in itertools.product(kps, kis, kds):
            tried += 1
            try:
                value = _rms(_scene(rig, "pid", 4.0, gains))
            except Exception:  # an unstable gain set runs into a limit or loses the object: not a candidate
                continue
            best = min(best, (value, gains))
    finally:
        rig.close()
    return best[1], best[0], tried


def _edge(realtime: bool = True) -> dict[str, Any]:
    """The single detection at the right image edge with the camera tilted 60°: pantilt's and the per-axis
    approach's final errors (rad) and pantilt's overshoot (rad)."""
    rig = _rig(realtime)
    try:
        camera = rig.config.camera.intrinsics
        out: dict[str, Any] = {}
        for how in ("ray", "per_axis"):
            rig.move_joints(0.0, 60 * DEG, wait=True, timeout=30.0)
            rig.loop.set(Setpoint("hold", rig.clock.now()), start=False)
            rig.loop.run_for(0.2)  # the pose history
            pan0, tilt0 = _true_joints(rig)
            u, v = camera.width - 1.0, camera.cy
            truth = tuple(float(c) for c in rig.geometry.forward(pan0, tilt0).rotate(camera.ray(u, v)))
            if how == "ray":
                tracker = Tracker(rig.geometry, camera, rig.pose_at)
                tracker.observe(Detection((u, v)), rig.clock.now())
                rig.loop.set(Setpoint("path", rig.clock.now(), path=tracker), start=False)
            else:
                x, y = camera.normalize(u, v)
                target = JointsTarget(pan0 - math.atan(x), tilt0 - math.atan(y))
                rig.loop.set(Setpoint("target", rig.clock.now(), target), start=False)
            approach = []
            for _ in range(int(3.0 / rig.loop.period)):
                rig.loop.run_for(rig.loop.period)
                approach.append(_angle(truth, rig.geometry.boresight(*_true_joints(rig))))  # type: ignore[arg-type]
            out[how] = approach[-1]
            if how == "ray":
                out["overshoot"] = max(0.0, approach[-1] - min(approach))
        return out
    finally:
        rig.close()


def run(quick: bool) -> list[Row]:
    seconds = 4.0 if quick else 6.0
    gains, tuned_rms, tried = _tune(quick)
    runs: dict[str, list[float]] = {"pid": [], "plain": [], "predict": []}
    rig = _rig(realtime=True)
    try:
        for seed in range(1 if quick else 3):  # interleaved: a load change hits all three alike
            for controller, found in runs.items():
                found.append(math.degrees(_rms(_scene(rig, controller, seconds, gains, seed=seed))))
    finally:
        rig.close()
    edge = _edge()
    stats = {name: stat_of(values) for name, values in runs.items()}
    results = {name: stat.median * DEG for name, stat in stats.items()}
    pid_name = "per-axis pixel PID (the anchor): RMS pointing error"
    ratio = results["pid"] / results["predict"]
    kp, ki, kd = gains
    return [
        Row(SECTION, pid_name, stats["pid"], unit="°",
            note=f"kP {kp:g} °/px, kI {ki:g} °/(px·s), kD {kd:g} °·s/px: the best of {tried} tried "
            f"(RMS {math.degrees(tuned_rms):.3f}° on the manual clock)"),
        Row(SECTION, "pantilt without prediction: RMS pointing error", stats["plain"],
            unit="°", anchor=pid_name, note="the last frame's ray, through the pose at its capture"),
        Row(SECTION, "pantilt (ray + filter + prediction): RMS pointing error",
            stats["predict"], unit="°", anchor=pid_name,
            note=f"{ratio:.1f}× lower than the PID; target ≥ 3×: {'meets' if ratio >= 3 else 'MISSES'}; "
            f"lower than without prediction: {'yes' if results['predict'] < results['plain'] else 'NO'}"),
        Row(SECTION, "edge detection at tilt 60°, per-axis angles: final error", fixed(math.degrees(edge["per_axis"])),
            unit="°", note="pan by −atan(x), tilt by −atan(y), independently"),
        Row(SECTION, "edge detection at tilt 60°, pantilt's ray: final error", fixed(math.degrees(edge["ray"])),
            unit="°", anchor="edge detection at tilt 60°, per-axis angles: final error",
            note=f"overshoot {math.degrees(edge['overshoot']):.3f}°; target within 0.1° and no overshoot: "
            f"{'meets' if edge['ray'] <= 0.1 * DEG and edge['overshoot'] <= 0.01 * DEG else 'MISSES'}"),
    ]
