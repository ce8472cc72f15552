"""Rig configuration: a TOML file → typed, validated, frozen config objects, and calibrated values written back.

A config names the bus, the pan and tilt joints, the mount, the camera offset, the site on the globe, presets,
landmarks, tours, safety limits and the control rate (the reference of every key is in the README,
"Configuration"). Units follow the key names: degrees (``_deg``, ``_dps``, ``_dps2``), metres (``_m``),
milliseconds (``_ms``), microseconds (``_us``), hertz, volts, degrees Celsius; ticks only for ``zero_ticks``. The
objects keep those config units in their fields and give SI values (radians, metres, seconds) through properties
and through
:meth:`RigConfig.geometry` and :meth:`JointConfig.joint`.

Three rooms:

- :mod:`pantilt.config.model`: the frozen dataclasses and what they derive (SI units, geometry, joints, TOML).
- :mod:`pantilt.config.parse`: reading and validating — every problem a :class:`~pantilt.errors.ConfigError`
  (a ValueError) naming the file, the dotted key (``pan.max_deg``) and what was expected — and the writers of
  calibrated values: :func:`write_zero_offsets`, :func:`write_landmark`, :func:`write_site_orientation`.
- :mod:`pantilt.config.toml_edit`: TOML text in and out, and the in-place editor that keeps a file's comments
  (:func:`~pantilt.config.toml_edit.set_values`, :func:`~pantilt.config.toml_edit.write_values`).

Quaternions are Hamilton, scalar first ``[w, x, y, z]``; Euler angles ``ypr_deg = [yaw, pitch, roll]`` are
intrinsic Z-Y′-X″. The mount orientation is ``q_world_base``; preset orientations and look-at points are in the
world frame, ``pan_deg``/``tilt_deg`` presets are joint angles.
"""

from __future__ import annotations

from pantilt.config.model import (
    BUILTIN_SOURCE,
    NAME_PATTERN,
    BusConfig,
    CameraConfig,
    ControlConfig,
    JointConfig,
    Landmark,
    MavlinkConfig,
    MountConfig,
    Preset,
    PresetKind,
    RigConfig,
    SafetyConfig,
    SiteConfig,
    Tour,
    TourStep,
    TrackingConfig,
)
from pantilt.config.parse import (
    default_config,
    load_config,
    loads_config,
    parse_config,
    write_landmark,
    write_site_orientation,
    write_zero_offsets,
)

__all__ = [
    "BUILTIN_SOURCE",
    "NAME_PATTERN",
    "BusConfig",
    "CameraConfig",
    "ControlConfig",
    "JointConfig",
    "Landmark",
    "MavlinkConfig",
    "MountConfig",
    "Preset",
    "PresetKind",
    "RigConfig",
    "SafetyConfig",
    "SiteConfig",
    "Tour",
    "TourStep",
    "TrackingConfig",
    "default_config",
    "load_config",
    "loads_config",
    "parse_config",
    "write_landmark",
    "write_site_orientation",
    "write_zero_offsets",
]
