"""Places on the globe (issue 13): ``pantilt solve --stdin`` of 10 000 ``{"geo": ...}`` lines in one process
beside 10 000 ``{"point": ...}`` lines (the rate of each), solve_geo() beside solve_point(), and the accuracy of
the azimuth and elevation against a geodesic reference (geographiclib's geodesics, the elevation on the
osculating sphere along them) from 100 m to 20 km.
"""

from __future__ import annotations

import io
import json
import math
import sys
from collections.abc import Callable
from typing import Any

import numpy as np

from benchmarks._timing import Row, interleaved
from pantilt.kinematics import PanTiltGeometry, Site

SECTION = "geo"


def _geo_reference_error() -> tuple[float, float, int]:
    """The largest azimuth and elevation error (degrees) of PanTiltGeometry.aer against the geodesic reference,
    over sites at mid-latitudes, the equator, the antimeridian and near both poles, places 100 m to 20 km away
    in five azimuths, 500 m below to 2000 m above the site; and the number of places."""
    from geographiclib.geodesic import Geodesic

    wgs84 = Geodesic.WGS84
    e2 = wgs84.f * (2.0 - wgs84.f)
    worst_az = worst_el = 0.0
    count = 0
    for lat0, lon0, h0 in ((47.37, 8.54, 408.0), (0.0, 0.0, 0.0), (10.0, 179.995, 15.0), (89.95, 30.0, 2800.0),
                           (-89.9, -120.0, 2835.0)):
        geometry = PanTiltGeometry(site=Site(lat0, lon0, h0, 0.0))
        w = 1.0 - e2 * math.sin(math.radians(lat0)) ** 2
        n, m = wgs84.a / math.sqrt(w), wgs84.a * (1.0 - e2) / w**1.5
        for distance in (100.0, 1000.0, 5000.0, 20000.0):
            for azimuth in (0.0, 37.0, 90.0, 181.0, 275.0):
                line = wgs84.Direct(lat0, lon0, azimuth, distance)
                a = math.radians(azimuth)
                radius = m * n / (m * math.sin(a) ** 2 + n * math.cos(a) ** 2)  # Euler's, in this azimuth
                theta = distance / radius
                for dh in (-500.0, 0.0, 300.0, 2000.0):
                    h = h0 + dh
                    up, across = (radius + h) * math.cos(theta) - (radius + h0), (radius + h) * math.sin(theta)
                    az, el, _ = geometry.aer(math.radians(line["lat2"]), math.radians(line["lon2"]), h)
                    worst_az = max(worst_az, abs(math.remainder(math.degrees(az) - azimuth, 360.0)))
                    worst_el = max(worst_el, abs(math.degrees(el) - math.degrees(math.atan2(up, across))))
                    count += 1
    return worst_az, worst_el, count


def _solve_stdin(text: str) -> Callable[[], Any]:
    """``pantilt solve --stdin --json`` on the built-in rig, in this process, reading ``text``."""
    from pantilt.cli import main

    def run() -> None:
        stdin, stdout = sys.stdin, sys.stdout
        sys.stdin, sys.stdout = io.StringIO(text), io.StringIO()
        try:
            status = main(["solve", "--stdin", "--json"])
        finally:
            sys.stdin, sys.stdout = stdin, stdout
        if status != 0:
            raise RuntimeError(f"pantilt solve --stdin exited {status}")

    return run


def run(quick: bool) -> list[Row]:
    from pantilt.config import default_config

    rows: list[Row] = []
    # The built-in rig: its camera offset and its site (what `pantilt solve` without --config solves for).
    geometry = default_config().geometry()
    site = geometry.site
    assert site is not None
    n = 2_000 if quick else 10_000
    rng = np.random.default_rng(13)
    # Places within 20 km of the site and 200 m below to 1 km above it; the same places as world points.
    lat = site.lat_deg + rng.uniform(-0.18, 0.18, n)
    lon = site.lon_deg + rng.uniform(-0.25, 0.25, n)
    height = site.height_m + rng.uniform(-200.0, 1000.0, n)
    places = list(zip(lat.tolist(), lon.tolist(), height.tolist(), strict=True))
    geo_lines = [json.dumps({"geo": [a, b, h]}) for a, b, h in places]
    points = [geometry.geo_to_world(math.radians(a), math.radians(b), h) for a, b, h in places]
    point_lines = [json.dumps({"point": [float(c) for c in p]}) for p in points]

    def stream(lines: list[str]) -> Callable[[], Any]:
        return _solve_stdin("\n".join(lines) + "\n")

    label = f"{n:,}".replace(",", " ")
    stats = interleaved({"point": stream(point_lines), "geo": stream(geo_lines)}, repeat=3 if quick else 5)
    point_name = f"solve --stdin, {label} point lines (one process)"
    rows.append(Row(SECTION, point_name, stats["point"], note=f"{n / stats['point'].median:,.0f} targets/s"))
    rows.append(
        Row(
            SECTION,
            f"solve --stdin, {label} geo lines (one process)",
            stats["geo"],
            anchor=point_name,
            note=f"{n / stats['geo'].median:,.0f} targets/s beside {n / stats['point'].median:,.0f} for points",
        )
    )
    place = (math.radians(float(lat[0])), math.radians(float(lon[0])), float(height[0]))
    point = points[0]
    number = 500 if quick else 5000
    calls = interleaved(
        {"point": lambda: geometry.solve_point(point), "geo": lambda: geometry.solve_geo(*place)},
        number=number,
        repeat=7 if quick else 15,
    )
    rows.append(Row(SECTION, "solve_point(), camera offset, 1 point", calls["point"]))
    worst_az, worst_el, count = _geo_reference_error()
    rows.append(
        Row(
            SECTION,
            "solve_geo(), camera offset, 1 place",
            calls["geo"],
            anchor="solve_point(), camera offset, 1 point",
            note=f"vs geographiclib, {count} places 100 m-20 km: max |d az| {worst_az:.1e}°, |d el| {worst_el:.1e}°",
            extra={"max_azimuth_error_deg": worst_az, "max_elevation_error_deg": worst_el, "places": count},
        )
    )
    return rows
