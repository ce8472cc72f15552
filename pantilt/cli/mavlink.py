"""``pantilt mavlink``: the rig as a MAVLink gimbal (Gimbal Protocol v2, manager and device in one component) for
ground stations, autopilots and MAVSDK, until Ctrl-C or SIGTERM (or ``--duration``).

Without ``--config``: the built-in simulated rig, so a dry run with a real ground station is one command
(QGroundControl listens on UDP 14550 of this host, where the default connection sends). The connection and ids come
from the config's ``[mavlink]``; the flags override them. At exit it prints what it received, applied, ignored and
dropped (``--json``: as one JSON object). SIGINT and SIGTERM stop the rig and apply ``safety.on_exit`` (exit status
130 and 143).
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from pantilt.cli._common import add_config_arg, add_json_arg

EPILOG = """\
the [mavlink] table of a rig config (every key optional):
  [mavlink]
  connection = "udpout:127.0.0.1:14550"   # pymavlink's: udpin:HOST:PORT, tcp:HOST:PORT, /dev/ttyAMA0,921600
  system_id = 1
  component_id = 154                       # MAV_COMP_ID_GIMBAL (171..175: GIMBAL2..6)
  gimbal_device_id = 1                     # 1..6: an integrated gimbal
  status_rate_hz = 10                      # GIMBAL_DEVICE_ATTITUDE_STATUS
  allowed_systems = [255]                  # only these system ids may take control (default: any)
  signing_key_file = "mavlink.key"         # MAVLink 2 signing: 32 bytes, raw or as 64 hex digits
  control_timeout_s = 3.0                  # a controller not heard for this long loses control

examples:
  pantilt mavlink                                    dry run, to QGroundControl on this host
  pantilt mavlink --connect udpin:127.0.0.1:14580    wait for a client (MAVSDK: udpout://127.0.0.1:14580)
  pantilt mavlink --config my-rig.toml --connect /dev/ttyAMA0,921600   on an autopilot's serial port
"""


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    text = "be a MAVLink gimbal (Gimbal Protocol v2) for ground stations, autopilots and MAVSDK"
    p = sub.add_parser(
        "mavlink",
        help=text,
        description=text + " (without --config: the built-in simulated rig, a dry run); needs pymavlink: "
        "pip install 'pantilt[mavlink]'",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_config_arg(p)
    p.add_argument("--connect", metavar="URL", help="a pymavlink connection string (default: [mavlink] connection)")
    p.add_argument("--system-id", metavar="N", type=int, help="MAVLink system id (1..255)")
    p.add_argument("--component-id", metavar="N", type=int, help="MAVLink component id (1..255; 154 = gimbal)")
    p.add_argument("--device-id", metavar="N", type=int, help="gimbal device id (1..6)")
    p.add_argument("--duration", metavar="S", help="stop after S seconds (default: until Ctrl-C or SIGTERM)")
    add_json_arg(p)
    p.set_defaults(handler=_mavlink)


def _check_id(value: int | None, flag: str, lo: int, hi: int) -> None:
    from pantilt.cli import UsageError

    if value is not None and not lo <= value <= hi:
        raise UsageError(f"{flag} must be an integer from {lo} to {hi}, got {value}")


def _mavlink(args: argparse.Namespace) -> int:
    from pantilt.cli._common import number_in_range
    from pantilt.config import default_config, load_config
    from pantilt.controller import PanTiltController
    from pantilt.mavlink import GimbalEndpoint, load_mavutil

    _check_id(args.system_id, "--system-id", 1, 255)
    _check_id(args.component_id, "--component-id", 1, 255)
    _check_id(args.device_id, "--device-id", 1, 6)
    duration = number_in_range(args.duration, "--duration", float("inf"), 0.0, 1e9, "a number of seconds >= 0")
    load_mavutil()  # pymavlink missing: say how to install it before connecting anything
    config = load_config(args.config) if args.config else default_config()
    connection = args.connect or config.mavlink.connection
    if config.bus.is_emulated:
        what = "the built-in simulated rig" if config.is_builtin else config.source
        print(f"dry run: emulated servos ({what}; {config.bus.port})", file=sys.stderr)
    status = 0
    endpoint: Any = None
    try:
        # The interrupt goes through the signal guard (which stops the rig and applies safety.on_exit first).
        with PanTiltController(config) as rig, rig.signal_guard():
            endpoint = GimbalEndpoint(
                rig,
                connection=connection,
                system_id=args.system_id,
                component_id=args.component_id,
                gimbal_device_id=args.device_id,
            )
            signed = ", signed" if config.mavlink.signing_key_file else ""
            print(
                f"MAVLink gimbal {endpoint.system_id}/{endpoint.component_id} (device {endpoint.device_id}) on "
                f"{connection}{signed}; Ctrl-C to stop",
                file=sys.stderr,
                flush=True,
            )
            with endpoint:
                address = endpoint.local_address
                if address is not None and address[0] not in ("127.0.0.1", "::1"):
                    # The user asked for it (udpin:0.0.0.0:…, a LAN address): say so, the gimbal is reachable.
                    print(f"listening on {address[0]}:{address[1]}: reachable from the network", file=sys.stderr)
                endpoint.run_for(duration)
    except KeyboardInterrupt:
        status = 130
    except SystemExit as exc:
        status = exc.code if isinstance(exc.code, int) else 143
    if endpoint is None:
        return status
    stats = endpoint.stats
    if args.json:
        print(json.dumps({"connection": connection, **stats.as_dict()}), flush=True)
    else:
        print(f"mavlink: {stats.summary()}", flush=True)
    return status
