"""Kinematics: one solve() against scipy's single from_quat + as_euler, a look-at with a camera offset (seen
exactly, and below the rig: the nearest-pointing search), solve_many of 10⁶ orientations against a bare
numpy pan/tilt expression and scipy's batch from_quat + as_euler (the same three angles). Places on the globe
are in [geo] (``benchmarks/geo.py``).

Targets (issue 3): solve() with a mount and continuity at most 5 µs median; solve_many within 2× of the bare
numpy expression and at least 2× faster than scipy's batch. The batch rows are measured interleaved (one run
of each in turn), so a load change on the shared machine hits all of them alike.
"""

from __future__ import annotations

import math
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from benchmarks._timing import Row, Stat, measure
from pantilt.kinematics import PanTiltGeometry
from pantilt.quaternion import Quaternion

SECTION = "kinematics"


def _interleaved(fns: dict[str, Callable[[], Any]], repeat: int) -> dict[str, Stat]:
    """Seconds per call of each function, the runs alternating between them."""
    for fn in fns.values():
        fn()  # warm-up
    samples: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(repeat):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            samples[name].append(time.perf_counter() - t0)
    out = {}
    for name, s in samples.items():
        s.sort()
        q = statistics.quantiles(s, n=10, method="inclusive") if len(s) > 1 else s * 9
        out[name] = Stat(statistics.median(s), q[0], q[-1], repeat, 1)
    return out


def _bare_pan_tilt(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The boresight decomposition alone: no mount, no roll, no continuity, no limits, no validation."""
    w, x, y, z = q.T
    dx = 1.0 - 2.0 * (y * y + z * z)
    dy = 2.0 * (x * y + w * z)
    dz = 2.0 * (x * z - w * y)
    return np.arctan2(dy, dx), np.arctan2(dz, np.hypot(dx, dy))


def run(quick: bool) -> list[Row]:
    from scipy.spatial.transform import Rotation

    ceiling = Quaternion.from_axis_angle((1.0, 0.0, 0.0), math.pi)
    geometry = PanTiltGeometry(mount=ceiling)
    narrow = PanTiltGeometry(mount=ceiling, pan_limits=(-2.6, 2.6), tilt_limits=(-0.5, 1.9))
    q = Quaternion.from_euler(0.7, -0.3, 0.2)
    xyzw = q.as_xyzw()
    current = (0.1, 0.2)
    rows: list[Row] = []
    number = 2000 if quick else 20000
    repeat = 7 if quick else 15
    scipy_single = measure(lambda: Rotation.from_quat(xyzw).as_euler("ZYX"), number=number // 10, repeat=repeat)
    rows.append(Row(SECTION, "scipy from_quat+as_euler, 1 orientation", scipy_single))
    anchor = rows[0].name
    rows.append(
        Row(
            SECTION,
            "solve(), ceiling mount + continuity",
            measure(lambda: geometry.solve(q, current=current), number=number, repeat=repeat),
            anchor=anchor,
            note="target ≤ 5 µs",
        )
    )
    rows.append(
        Row(
            SECTION,
            "solve(), narrow limits, flip allowed",
            measure(lambda: narrow.solve(q, current=current), number=number, repeat=repeat),
            anchor=anchor,
        )
    )
    beyond = Quaternion.from_euler(2.9, -1.2, 0.0)  # behind and up: beyond both limits of `narrow`
    rows.append(
        Row(
            SECTION,
            "solve(), unreachable (nearest pointing)",
            measure(lambda: narrow.solve(beyond, current=current), number=number // 4, repeat=repeat),
            anchor=anchor,
        )
    )

    # The built-in rig's camera offset: a point straight below needs a tilt past −90°, so the look-at takes the
    # nearest-pointing search (issue 11); the same point 2 m ahead and 1 m below is seen exactly.
    rig = PanTiltGeometry(camera_offset=(0.03, 0.0, 0.02))
    rows.append(
        Row(
            SECTION,
            "solve_point(), camera offset, seen exactly",
            measure(lambda: rig.solve_point((2.0, 0.5, -1.0), current=current), number=number // 4, repeat=repeat),
            anchor=anchor,
        )
    )
    rows.append(
        Row(
            SECTION,
            "solve_point(), camera offset, below the rig",
            measure(lambda: rig.solve_point((0.01, 0.0, -1.0), current=current), number=number // 200, repeat=repeat),
            anchor=anchor,
            note="nearest pointing: bounded search, refined",
        )
    )

    n = 100_000 if quick else 1_000_000
    # About half of random orientations are beyond these limits: the vectorised nearest-pointing path.
    limited = PanTiltGeometry(mount=ceiling, pan_limits=(-2.6, 2.6), tilt_limits=(-0.5, 1.0))
    rng = np.random.default_rng(7)
    batch = rng.normal(size=(n, 4))
    batch /= np.linalg.norm(batch, axis=1, keepdims=True)
    batch_xyzw = np.ascontiguousarray(batch[:, [1, 2, 3, 0]])
    stats = _interleaved(
        {
            "bare": lambda: _bare_pan_tilt(batch),
            "many": lambda: geometry.solve_many(batch),
            "limited": lambda: limited.solve_many(batch),
            "scipy": lambda: Rotation.from_quat(batch_xyzw).as_euler("ZYX"),
        },
        repeat=5 if quick else 9,
    )
    label = f"{n:.0e}".replace("+0", "")
    bare_name = f"numpy pan/tilt expression, {label}"
    rows.append(Row(SECTION, bare_name, stats["bare"]))
    speedup = stats["scipy"].median / stats["many"].median
    rows.append(
        Row(
            SECTION,
            f"solve_many {label} (ceiling, continuity, roll)",
            stats["many"],
            anchor=bare_name,
            note=f"{speedup:.2f}x faster than scipy batch (targets: ≥ 0.5x vs numpy, ≥ 2x vs scipy)",
        )
    )
    clamped = int(limited.solve_many(batch).clamped.sum())
    rows.append(
        Row(
            SECTION,
            f"solve_many {label}, pan ±149°, tilt -29..57°",
            stats["limited"],
            anchor=bare_name,
            note=f"{clamped / n:.0%} of the rows clamped to the nearest pointing",
        )
    )
    rows.append(Row(SECTION, f"scipy from_quat+as_euler, {label}", stats["scipy"], anchor=bare_name))
    return rows
