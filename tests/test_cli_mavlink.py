"""``pantilt mavlink``: the dry run on the built-in simulated rig, driven over UDP on 127.0.0.1 by a pymavlink ground
station, in a real process on the real clock (outcomes asserted with generous deadlines, never durations); SIGINT
ends it cleanly with the counts printed."""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import time

import pytest

pytest.importorskip("pymavlink")

from scipy.spatial.transform import Rotation

from pantilt.cli import build_parser
from pantilt.mavlink import load_mavutil

mavutil = load_mavutil()
mav = mavutil.mavlink
DEADLINE_S = 20.0


def test_mavlink_command_dry_run_driven_by_a_ground_station() -> None:
    gcs = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255, source_component=190)
    port = gcs.port.getsockname()[1]
    command = [sys.executable, "-m", "pantilt", "mavlink", "--connect", f"udpout:127.0.0.1:{port}", "--json"]
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        beat = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=DEADLINE_S)
        assert beat is not None, "no heartbeat from pantilt mavlink"
        assert (beat.type, beat.get_srcComponent()) == (mav.MAV_TYPE_GIMBAL, 154)
        gcs.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE)
        gcs.mav.command_long_send(1, 154, mav.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, 0, -2, -2, -2, -2, 0, 0, 0)
        nan = math.nan
        gcs.mav.command_long_send(1, 154, mav.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, 0, -20, 30, nan, nan, 0, 0, 0)
        angles = None
        end = time.monotonic() + DEADLINE_S
        while time.monotonic() < end:
            status = gcs.recv_match(type="GIMBAL_DEVICE_ATTITUDE_STATUS", blocking=True, timeout=1.0)
            if status is None or not all(map(math.isfinite, status.q)):
                continue  # NaN: no state read yet
            w, x, y, z = status.q
            angles = Rotation.from_quat([x, y, z, w]).as_euler("ZYX", degrees=True)
            if abs(angles[0] - 30.0) < 0.2 and abs(angles[1] + 20.0) < 0.2:
                break
        assert angles is not None and angles[:2] == pytest.approx((30.0, -20.0), abs=0.2)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=DEADLINE_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        gcs.close()
    assert proc.returncode == 130, err
    assert "dry run: emulated servos" in err
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["acks"] == {"MAV_RESULT_ACCEPTED": 2}
    assert summary["sent"]["HEARTBEAT"] >= 1
    assert summary["received"]["COMMAND_LONG"] == 2


def test_mavlink_flags_are_checked() -> None:
    parser = build_parser()
    args = parser.parse_args(["mavlink", "--system-id", "300"])
    from pantilt.cli import UsageError

    with pytest.raises(UsageError, match="--system-id must be an integer from 1 to 255"):
        args.handler(args)
    args = parser.parse_args(["mavlink", "--device-id", "0"])
    with pytest.raises(UsageError, match="--device-id"):
        args.handler(args)
