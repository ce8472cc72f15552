"""How a MAVLink setpoint becomes a controller setpoint: attitudes and angles (FRD, with their frame flags), rates,
RETRACT and NEUTRAL, a region of interest — through the controller's public thread-safe API only.

- An attitude wholly in the vehicle's frame is a fixed target (:meth:`~PanTiltController.set_target`); one held in
  the earth frame (yaw to north, or pitch to the horizon) is a path (:meth:`~PanTiltController.set_path`) solved
  every control cycle against the vehicle's attitude predicted :attr:`~pantilt.controller.loop.ControlLoop.lag_s`
  ahead (the servos trail the goals by that much), or against the fixed mount's (the config's site) when no vehicle
  is heard (:mod:`pantilt.mavlink.earth`).
- Rates go to :meth:`~PanTiltController.set_rates`: a stream's deadman is the loop's; rates a *command* gave are
  renewed here while their sender's heartbeat is heard (a command is sent once, and should last until changed).
- RETRACT is the park pose (torque released there when ``safety.on_exit`` is "release", and back on with the next
  setpoint); NEUTRAL is the joints' zero, forward and level.

What the controller refuses (a fault, a target it cannot take) and what is out of range is raised as
:class:`~pantilt.mavlink.protocol.Refused`, which the endpoint counts (and answers, for a command). Radians, rad/s,
seconds of the controller's clock.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import pantilt.mavlink.frames as frames
from pantilt.errors import PantiltError
from pantilt.mavlink.earth import VehicleAttitude, fixed_attitude, follows_vehicle, world_orientation
from pantilt.mavlink.protocol import (
    NEUTRAL,
    RETRACT,
    YAW_IN_EARTH_FRAME,
    YAW_IN_VEHICLE_FRAME,
    YAW_LOCK,
    Refused,
    Source,
)
from pantilt.quaternion import Quaternion
from pantilt.targets import JointsTarget, OrientationTarget

if TYPE_CHECKING:
    from pantilt.controller import PanTiltController

__all__ = ["Setpoints"]

log = logging.getLogger("pantilt.mavlink")

#: |q| further than this from 1 is not an attitude: refused.
UNIT_TOLERANCE = 0.01
#: The flags a setpoint keeps in the manager status (lock, frame, retract, neutral).
_STATUS_FLAG_MASK = 0x7F
#: A retracted rig this close (rad) to the park pose, at rest, is parked: torque may be released.
_PARKED_RAD = math.radians(0.5)


class Setpoints:
    """The setpoint side of one endpoint (see the module). ``heard``: when each source's heartbeat was last heard
    (clock s; the endpoint's, shared); ``control_timeout_s``: how long a silent sender's command rates last;
    ``on_change()``: the status flags changed (the endpoint sends GIMBAL_MANAGER_STATUS at once)."""

    def __init__(
        self,
        rig: PanTiltController,
        heard: dict[Source, float],
        control_timeout_s: float,
        on_change: Callable[[], None],
    ) -> None:
        self.rig = rig
        self._heard = heard
        self._control_timeout_s = control_timeout_s
        self._on_change = on_change
        #: The GIMBAL_MANAGER_FLAGS of the last setpoint (the manager status shows them).
        self.flags = YAW_IN_VEHICLE_FRAME
        #: Whether the last attitude setpoint was clamped into the limits (pan, tilt).
        self.clamped = (False, False)
        #: The roll (rad) of the last attitude setpoint that two axes cannot do.
        self.roll_residual = 0.0
        #: The vehicle's last attitude (None before any: a fixed mount).
        self.vehicle: VehicleAttitude | None = None
        site = rig.geometry.site
        self._fixed = fixed_attitude(Quaternion.from_matrix(site.rotation) if site is not None else None)
        self._path: Callable[[float], object] | None = None  # the earth-lock path last given to the loop
        self._command_rates: tuple[float, float, Source] | None = None  # rates a command set, renewed here
        self._retracted = False
        self._retract_release = False  # release torque once the park pose is reached (safety.on_exit)
        self._torque_off = False
        self._park = (0.0, 0.0)  # the park pose's joints (rad), once retracted

    # ------------------------------------------------------------------ in

    def attitude(
        self, flags: int, q: Any, pitch_rate: float, yaw_rate: float, source: Source, *, from_command: bool = False
    ) -> None:
        """GIMBAL_MANAGER_SET_ATTITUDE / GIMBAL_DEVICE_SET_ATTITUDE: the quaternion (FRD) when it is set, else
        the rates (pitch, yaw rad/s; NaN: not set)."""
        if self._special(flags, source):
            return
        values = [float(v) for v in q]
        if all(math.isfinite(v) for v in values):
            unit = unit_quaternion(values)
            if unit is None:
                raise Refused("quaternion not of unit length")
            self._orientation(unit, flags, source)
            return
        if not all(math.isnan(v) for v in values):
            # NaN in all four says "no attitude, the rates"; NaN or inf in some of them says nothing clear
            raise Refused("quaternion partly not a number")
        self._rates(pitch_rate, yaw_rate, flags, source, from_command=from_command)

    def pitch_yaw(
        self,
        flags: int,
        pitch: float,
        yaw: float,
        pitch_rate: float,
        yaw_rate: float,
        source: Source,
        *,
        from_command: bool = False,
    ) -> None:
        """SET_PITCHYAW, SET_MANUAL_CONTROL (scaled) and DO_GIMBAL_MANAGER_PITCHYAW: the angles (rad) when either is
        set (the other axis kept where it is), else the rates (rad/s)."""
        if self._special(flags, source):
            return
        if math.isfinite(pitch) or math.isfinite(yaw):
            if not math.isfinite(pitch) or not math.isfinite(yaw):
                # one angle not set: keep the other axis where it is (vehicle frame)
                state = self.rig.loop.latest_state()
                here = (state.pan, state.tilt) if state is not None else (self.rig.goal or (0.0, 0.0))
                here_pitch, here_yaw = frames.angles_from_joints(*here)
                pitch = pitch if math.isfinite(pitch) else here_pitch
                yaw = yaw if math.isfinite(yaw) else here_yaw
                flags &= ~YAW_IN_EARTH_FRAME
            if abs(pitch) > 4.0 * math.pi or abs(yaw) > 1e5:
                raise Refused("angle out of range")
            self._orientation(frames.euler_frd(0.0, pitch, yaw), flags, source)
            return
        self._rates(pitch_rate, yaw_rate, flags, source, from_command=from_command)

    def target(self, target: object, source: Source) -> None:
        """A target the controller takes as it is (an ROI's place, the joints where the rig is)."""
        self._set(lambda: self.rig.set_target(target), flags=self.flags & ~(RETRACT | NEUTRAL), source=source)

    # ------------------------------------------------------------------ over time (the endpoint's thread)

    def service(self, now: float) -> None:
        """Renew a command's rates while their sender is heard; release a retracted rig's torque once parked."""
        self._renew_command_rates(now)
        self._check_retract()

    def drop_rates_of(self, sources: tuple[Source | None, ...]) -> None:
        """Stop renewing command rates of a sender not among ``sources`` (it lost control)."""
        held = self._command_rates
        if held is not None and held[2] not in sources:
            self._command_rates = None  # not renewed: the deadman brings the rig to rest

    def stop(self) -> None:
        """The endpoint stops: rates stop, an earth lock with nobody to feed it holds where the rig is."""
        setpoint = self.rig.loop.setpoint
        try:
            if setpoint.kind == "rates":
                self.rig.set_rates(0.0, 0.0)
            elif setpoint.kind == "path" and setpoint.path is self._path:
                state = self.rig.loop.latest_state()
                if state is not None:
                    self.rig.set_joints(state.pan, state.tilt)
        except PantiltError as exc:
            log.warning("stopping the endpoint's setpoint: %s", exc)

    # ------------------------------------------------------------------ the pieces

    def _special(self, flags: int, source: Source) -> bool:
        """RETRACT and NEUTRAL: True when the flags asked one of them."""
        if flags & RETRACT:
            if self._retracted:
                return True  # a stream of retract setpoints: once is enough (and keeps a released rig released)
            park = self.rig.config.control.park.pose
            solution = park.solve(self.rig.geometry, current=self.rig.goal)
            self._set(lambda: self.rig.set_target(park), flags=RETRACT, source=source)
            self._park = (float(solution.pan), float(solution.tilt))
            self._retract_release = self.rig.config.safety.on_exit == "release"
            self._retracted = True
            return True
        if flags & NEUTRAL:
            self._set(lambda: self.rig.set_joints(0.0, 0.0), flags=NEUTRAL, source=source)
            return True
        return False

    def _orientation(self, setpoint: Quaternion, flags: int, source: Source) -> None:
        """An FRD attitude with its frame flags: relative to the rig's base (a fixed target), or held against the
        vehicle's (or the fixed mount's) attitude, solved every cycle (a path)."""
        rig = self.rig
        if follows_vehicle(flags):
            target = OrientationTarget(frames.frd_to_flu(setpoint))
            self._note(target.solve(rig.geometry, current=rig.goal))
            self._set(lambda: rig.set_target(target), flags=flags, source=source)
            return
        cache: dict[str, Any] = {}

        def pointing(t: float) -> JointsTarget:
            # Where the vehicle will be when the servos get there: they trail the loop's goals (lag_s). A stream
            # that stopped leaves the last prediction (at most MAX_PREDICT_S ahead): no swing to another frame.
            vehicle = self.vehicle.at(t + rig.loop.lag_s) if self.vehicle is not None else None
            if vehicle is None and "fixed" in cache:
                return cache["fixed"]  # type: ignore[no-any-return]
            attitude = vehicle if vehicle is not None else self._fixed
            target = OrientationTarget(world_orientation(setpoint, flags, attitude))
            solution = target.solve(rig.geometry, current=cache.get("current", rig.goal))
            self._note(solution)
            joints = JointsTarget(float(solution.pan), float(solution.tilt))
            cache["current"] = (joints.pan, joints.tilt)
            if vehicle is None:
                cache["fixed"] = joints
            return joints

        self._set(lambda: rig.set_path(pointing), flags=flags, source=source)
        self._path = pointing

    def _note(self, solution: Any) -> None:
        clamped = bool(solution.clamped)
        self.clamped = (clamped, clamped)
        self.roll_residual = float(solution.roll_residual)

    def _rates(self, pitch_rate: float, yaw_rate: float, flags: int, source: Source, *, from_command: bool) -> None:
        if not (math.isfinite(pitch_rate) or math.isfinite(yaw_rate)):
            raise Refused("nothing set (all NaN)")
        pan_rate, tilt_rate = frames.joint_rates(
            pitch_rate if math.isfinite(pitch_rate) else 0.0, yaw_rate if math.isfinite(yaw_rate) else 0.0
        )
        config = self.rig.config
        slack = 1.0 + 1e-9
        if abs(pan_rate) > config.pan.max_speed_rad_s * slack or abs(tilt_rate) > config.tilt.max_speed_rad_s * slack:
            raise Refused("rate beyond the max speed")
        self._set(lambda: self.rig.set_rates(pan_rate, tilt_rate), flags=flags, source=source)
        self.clamped = (False, False)
        if from_command and (pan_rate or tilt_rate):
            self._command_rates = (pan_rate, tilt_rate, source)
            self._heard[source] = max(self._heard.get(source, -math.inf), self.rig.clock.now())

    def _set(self, apply: Callable[[], None], *, flags: int, source: Source) -> None:
        """Give the controller a setpoint: torque back on after a retract released it; the flags kept for the
        status. A refusal by the controller (a fault, a target it cannot take) is raised as Refused (FAILED)."""
        self._command_rates = None
        self._retract_release = False
        self._retracted = False
        try:
            if self._torque_off:
                self.rig.set_torque(True)
                self._torque_off = False
            apply()
        except PantiltError as exc:
            log.warning("setpoint from %d/%d refused: %s", *source, exc)
            raise Refused(f"refused by the rig: {type(exc).__name__}", "MAV_RESULT_FAILED") from None
        flags &= _STATUS_FLAG_MASK
        if not flags & (YAW_IN_EARTH_FRAME | YAW_IN_VEHICLE_FRAME):
            flags |= YAW_IN_EARTH_FRAME if flags & YAW_LOCK else YAW_IN_VEHICLE_FRAME
        if flags != self.flags:
            self.flags = flags
            self._on_change()

    def _renew_command_rates(self, now: float) -> None:
        held = self._command_rates
        if held is None:
            return
        pan_rate, tilt_rate, source = held
        setpoint = self.rig.loop.setpoint
        if setpoint.kind != "rates" or setpoint.rates != (pan_rate, tilt_rate):
            self._command_rates = None  # another setpoint replaced them (through the API, say)
            return
        if now - self._heard.get(source, -math.inf) > self._control_timeout_s:
            self._command_rates = None  # the sender fell silent: the loop's deadman takes it from here
            return
        if now - setpoint.time >= 0.5 * self.rig.config.control.setpoint_timeout_s:
            try:
                self.rig.set_rates(pan_rate, tilt_rate)
            except PantiltError as exc:
                log.warning("renewing the rates: %s", exc)
                self._command_rates = None

    def _check_retract(self) -> None:
        if not self._retract_release:
            return
        state = self.rig.loop.latest_state()
        if state is None or state.moving:
            return
        if max(abs(state.pan - self._park[0]), abs(state.tilt - self._park[1])) > _PARKED_RAD:
            return  # not there yet
        self._retract_release = False
        try:
            self.rig.loop.hold()
            self.rig.set_torque(False)
            self._torque_off = True
        except PantiltError as exc:
            log.warning("releasing torque after the retract: %s", exc)


def unit_quaternion(values: Any) -> Quaternion | None:
    """A quaternion (w, x, y, z) within :data:`UNIT_TOLERANCE` of unit length, normalized; None otherwise."""
    try:
        w, x, y, z = (float(v) for v in values)
    except (TypeError, ValueError):
        return None
    if not all(math.isfinite(v) for v in (w, x, y, z)):
        return None
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if abs(norm - 1.0) > UNIT_TOLERANCE:
        return None
    return Quaternion(w / norm, x / norm, y / norm, z / norm)
