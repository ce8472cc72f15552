"""The rig's place on the globe: WGS84 geodetic coordinates ↔ the world frame, through :mod:`pymap3d`.

A :class:`Site` says how the world frame (where orientations, directions and points are given) sits on the
globe, so that every world-frame target keeps its meaning when a site is added:

* **origin**: the site's point — latitude, longitude (degrees, WGS84) and height above the WGS84 ellipsoid
  (metres). With ``[mount] position_m = [0, 0, 0]`` (the default) it is where the pan and tilt axes meet.
* **axes**: the local ENU frame at that point (x east, y north, z up along the ellipsoid normal, as pymap3d
  defines it), turned about up so that world +x points at the compass heading ``heading_deg`` (clockwise from
  true north), then tilted by ``level_deg = (roll, pitch)``::

      R_enu_world = R(qz(90° − heading) ⊗ qy(pitch) ⊗ qx(roll))

  — intrinsic Z-Y′-X″ Euler angles in a z-up frame, the convention of ``[mount] ypr_deg`` (a positive pitch
  lowers world +x, a positive roll raises world +y). With an upright mount the world frame is the base frame
  (x forward, y left, z up), so ``heading_deg`` is the compass heading of the rig's forward axis and
  ``level_deg`` the roll and pitch of its base. The mount stays what it was: ``q_world_base``.

So the world frame remains the rig's own (a calibrated heading or level moves no world-frame preset); only the
places on the globe are mapped into it. Compass heading and azimuth are clockwise from true north; pan is
counter-clockwise from the base's forward axis: with an upright, level rig, azimuth = heading − pan.

**Datums** (:data:`ALTITUDES`) — which height a place's height is:

* ``"ellipsoid"``: height above the WGS84 ellipsoid (GNSS receivers' native height);
* ``"msl"``: altitude above mean sea level (the geoid), made an ellipsoid height with the site's geoid
  separation N: h = H + N (``geoid_separation_m``; N changes by about a metre over tens of kilometres, so one
  value serves the places around the site);
* ``"relative"``: height above the site's own height (MAVSDK's ROI altitude is relative to home: the site is
  home).

**Validation** (every check an :class:`~pantilt.errors.InputError` naming the value): latitudes beyond ±90° and
longitudes beyond ±180° are refused, not wrapped (a longitude of 190° is a 0…360 format or a units mistake —
degrees given where radians go — and wrapping would hide both); NaN and infinities; heights below
:data:`MIN_HEIGHT_M` (under the deepest ocean floor, where the ellipsoid coordinates stop being a place) or
above :data:`MAX_HEIGHT_M` (past geostationary orbit: a units mistake). Geodetic angles are radians in the
Python API, degrees in the config, on the command line and in JSON (``lat_deg``, ``{"geo": [...]}``).

No ellipsoid formula is written here: geodetic ↔ ECEF ↔ ENU is pymap3d's; azimuth, elevation and range are the
atan2s and length of its ENU vector.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Any, Final, Literal, TypeAlias

from pantilt._validate import real
from pantilt.errors import InputError
from pantilt.quaternion import Quaternion

__all__ = [
    "ALTITUDES",
    "MAX_HEIGHT_M",
    "MAX_LEVEL_DEG",
    "MIN_HEIGHT_M",
    "MIN_RANGE_M",
    "SITE_HEIGHT_LIMITS_M",
    "Altitude",
    "Site",
    "check_altitude",
    "check_place",
    "check_place_deg",
]

Altitude: TypeAlias = Literal["ellipsoid", "msl", "relative"]
Vec3: TypeAlias = tuple[float, float, float]
Matrix3: TypeAlias = tuple[Vec3, Vec3, Vec3]

#: The datums a place's height may be given in (see the module documentation).
ALTITUDES: Final = ("ellipsoid", "msl", "relative")
#: The lowest height (metres above the ellipsoid) of a place: below the deepest ocean floor (−11 km, the geoid
#: within ±110 m of the ellipsoid). Much lower, geodetic coordinates fold through the Earth's centre.
MIN_HEIGHT_M: Final = -12_000.0
#: The highest height (metres) of a place: 100 000 km, past geostationary orbit (35 786 km). More is a units
#: mistake (millimetres, or a degE7 value) rather than a target.
MAX_HEIGHT_M: Final = 1e8
#: The site's own height (metres above the ellipsoid): from the ocean floor to the edge of space.
SITE_HEIGHT_LIMITS_M: Final = (MIN_HEIGHT_M, 100_000.0)
#: The site's level, each of roll and pitch (degrees): a rig more tilted than this has a mount, not a level.
MAX_LEVEL_DEG: Final = 45.0
#: A place closer than this (metres) to the rig is the rig itself: there is no direction to aim at. (Degrees at
#: nine decimals resolve 0.1 mm; the ECEF arithmetic leaves about 1e-9 m of rounding.)
MIN_RANGE_M: Final = 1e-3

_HALF_PI: Final = 0.5 * math.pi
#: pymap3d's WGS84, made once (its functions otherwise build it again on every call).
@functools.cache
def _geodesy() -> tuple[Any, Any]:
    """pymap3d and its WGS84 ellipsoid, imported at the first place on the globe (a command that never meets
    one, such as a plain aim, does not pay for the import)."""
    import pymap3d

    return pymap3d, pymap3d.Ellipsoid.from_name("wgs84")


def _finite(value: object, what: str) -> float:
    return real(value, what)


def check_place(lat: object, lon: object, height: object, *, what: str = "place") -> tuple[float, float, float]:
    """``(lat, lon, height)`` as floats — latitude and longitude in radians, height in metres — or InputError
    naming ``what`` and the value: not a finite real number, a latitude beyond ±π/2 (±90°), a longitude beyond ±π
    (±180°, refused rather than wrapped), a height outside :data:`MIN_HEIGHT_M` … :data:`MAX_HEIGHT_M`."""
    lat_f = _finite(lat, f"{what} latitude")
    lon_f = _finite(lon, f"{what} longitude")
    height_f = _finite(height, f"{what} height")
    if abs(lat_f) > _HALF_PI:
        raise InputError(
            f"{what} latitude {lat_f:g} rad ({math.degrees(lat_f):g}°) is beyond ±π/2 (±90°): latitudes are "
            "radians here (math.radians of degrees north)"
        )
    if abs(lon_f) > math.pi:
        raise InputError(
            f"{what} longitude {lon_f:g} rad ({math.degrees(lon_f):g}°) is beyond ±π (±180°): longitudes are "
            "radians east within ±π (a longitude is not wrapped: give 0…360° formats as −180…180)"
        )
    _check_height(height_f, what)
    return lat_f, lon_f, height_f


def check_place_deg(
    lat_deg: object, lon_deg: object, height: object, *, what: str = "place"
) -> tuple[float, float, float]:
    """:func:`check_place` for degrees: ``(lat_deg, lon_deg, height)`` as floats, the messages in degrees."""
    lat_f = _finite(lat_deg, f"{what} latitude")
    lon_f = _finite(lon_deg, f"{what} longitude")
    height_f = _finite(height, f"{what} height")
    if abs(lat_f) > 90.0:
        raise InputError(f"{what} latitude {lat_f:g}° is beyond ±90°: give degrees north, −90 … 90")
    if abs(lon_f) > 180.0:
        raise InputError(
            f"{what} longitude {lon_f:g}° is beyond ±180°: give degrees east, −180 … 180 (a longitude is not "
            "wrapped: a 0…360° longitude above 180 is that minus 360)"
        )
    _check_height(height_f, what)
    return lat_f, lon_f, height_f


def _check_height(height: float, what: str) -> None:
    if not MIN_HEIGHT_M <= height <= MAX_HEIGHT_M:
        raise InputError(
            f"{what} height {height:g} m is outside {MIN_HEIGHT_M:g} … {MAX_HEIGHT_M:g} m (metres, from below the "
            "deepest ocean floor to past geostationary orbit)"
        )


def check_altitude(altitude: object) -> Altitude:
    """``altitude`` as one of :data:`ALTITUDES`, or InputError listing them."""
    if altitude == "ellipsoid":
        return "ellipsoid"
    if altitude == "msl":
        return "msl"
    if altitude == "relative":
        return "relative"
    raise InputError(
        f"altitude must be one of {', '.join(repr(a) for a in ALTITUDES)} (the datum of the height), got {altitude!r}"
    )


@dataclass(frozen=True)
class Site:
    """Where the rig stands on the globe and which way it faces (module documentation: the frames and datums).

    ``lat_deg``, ``lon_deg``: WGS84 latitude (north positive) and longitude (east positive), degrees.
    ``height_m``: height above the WGS84 ellipsoid, metres. ``heading_deg``: the compass heading of world +x
    (with an upright mount the rig's forward axis), clockwise from true north. ``level_deg``: ``(roll, pitch)``
    of the world frame from the local level, degrees (Z-Y′-X″, as ``[mount] ypr_deg``). ``geoid_separation_m``:
    the geoid height N at the site (h = H + N), needed only for ``"msl"`` heights. Immutable; validated on
    construction (InputError naming the field).
    """

    lat_deg: float
    lon_deg: float
    height_m: float
    heading_deg: float
    level_deg: tuple[float, float] = (0.0, 0.0)
    geoid_separation_m: float | None = None
    # Derived once: world → ENU rotation, its inverse, and the origin in ECEF (metres).
    _to_enu: Matrix3 = field(init=False, repr=False, compare=False)
    _from_enu: Matrix3 = field(init=False, repr=False, compare=False)
    _origin_ecef: Vec3 | None = field(init=False, repr=False, compare=False)  # the site's ECEF, at first use

    def __post_init__(self) -> None:
        lat, lon, _ = check_place_deg(self.lat_deg, self.lon_deg, 0.0, what="site")
        height = _finite(self.height_m, "site height_m")
        low, high = SITE_HEIGHT_LIMITS_M
        if not low <= height <= high:
            raise InputError(f"site height_m {height:g} m is outside {low:g} … {high:g} m above the ellipsoid")
        heading = _finite(self.heading_deg, "site heading_deg")
        try:
            roll, pitch = (float(c) for c in self.level_deg)
        except (TypeError, ValueError):
            raise InputError(
                f"site level_deg must be a (roll, pitch) pair in degrees, got {self.level_deg!r}"
            ) from None
        for name, angle in (("roll", roll), ("pitch", pitch)):
            if not abs(_finite(angle, f"site level_deg {name}")) <= MAX_LEVEL_DEG:
                raise InputError(
                    f"site level_deg {name} {angle:g}° is beyond ±{MAX_LEVEL_DEG:g}°: a rig tilted that far "
                    "is described by [mount], not by its level"
                )
        separation = self.geoid_separation_m
        if separation is not None:
            separation = _finite(separation, "site geoid_separation_m")
        for name, value in (
            ("lat_deg", lat),
            ("lon_deg", lon),
            ("height_m", height),
            ("heading_deg", heading),
            ("level_deg", (roll, pitch)),
            ("geoid_separation_m", separation),
        ):
            object.__setattr__(self, name, value)
        q = Quaternion.from_euler(math.radians(90.0 - heading), math.radians(pitch), math.radians(roll))
        to_enu = tuple(tuple(float(v) for v in row) for row in q.to_matrix())
        from_enu = tuple(tuple(to_enu[j][i] for j in range(3)) for i in range(3))
        object.__setattr__(self, "_to_enu", to_enu)
        object.__setattr__(self, "_from_enu", from_enu)
        object.__setattr__(self, "_origin_ecef", None)

    def _origin(self) -> Vec3:
        """The site's point in ECEF (metres), computed at the first place asked of it."""
        origin = self._origin_ecef
        if origin is None:
            pymap3d, wgs84 = _geodesy()
            x0, y0, z0 = pymap3d.geodetic2ecef(self.lat_deg, self.lon_deg, self.height_m, ell=wgs84)
            origin = (float(x0), float(y0), float(z0))
            object.__setattr__(self, "_origin_ecef", origin)
        return origin

    # ----------------------------------------------------------------------------------- datums

    def ellipsoid_height(self, height: float, altitude: Altitude = "ellipsoid") -> float:
        """``height`` (metres, in the datum ``altitude``) as a height above the WGS84 ellipsoid: as it is for
        ``"ellipsoid"``, + the site's geoid separation for ``"msl"`` (InputError when the site has none), + the
        site's height for ``"relative"``."""
        datum = check_altitude(altitude)
        if datum == "ellipsoid":
            return height
        if datum == "relative":
            return self.height_m + height
        if self.geoid_separation_m is None:
            raise InputError(
                "an \"msl\" height needs the site's geoid separation: give [site] as altitude_msl_m with "
                "geoid_separation_m (or give the place's height above the ellipsoid)"
            )
        return height + self.geoid_separation_m

    # ----------------------------------------------------------------------------------- frames

    @property
    def rotation(self) -> Matrix3:
        """``R_enu_world``: world-frame vectors → ENU at the site (rows of the 3×3 matrix)."""
        return self._to_enu

    def enu_from_world(self, vector: Vec3) -> Vec3:
        """A world-frame vector in ENU at the site (metres or any unit)."""
        return _apply(self._to_enu, vector)

    def world_from_enu(self, vector: Vec3) -> Vec3:
        """An ENU vector at the site in the world frame."""
        return _apply(self._from_enu, vector)

    def to_enu(self, lat: float, lon: float, height: float) -> Vec3:
        """The ENU vector (metres, at and from the site's point) of a place: latitude, longitude in radians,
        height above the ellipsoid in metres (pymap3d: the place's ECEF minus the site's, turned into ENU)."""
        pymap3d, wgs84 = _geodesy()
        x, y, z = pymap3d.geodetic2ecef(lat, lon, height, ell=wgs84, deg=False)
        x0, y0, z0 = self._origin()
        lat0, lon0 = math.radians(self.lat_deg), math.radians(self.lon_deg)
        east, north, up = pymap3d.ecef2enuv(float(x) - x0, float(y) - y0, float(z) - z0, lat0, lon0, deg=False)
        return float(east), float(north), float(up)

    def to_world(self, lat: float, lon: float, height: float) -> Vec3:
        """The world point (metres, from the site's point) of a place: :meth:`to_enu`, then turned by the
        heading and level."""
        return self.world_from_enu(self.to_enu(lat, lon, height))

    def to_geodetic(self, point: Vec3) -> tuple[float, float, float]:
        """``(lat, lon, height)`` — radians, metres above the ellipsoid — of a world point (metres)."""
        east, north, up = self.enu_from_world(point)
        lat0, lon0 = math.radians(self.lat_deg), math.radians(self.lon_deg)
        pymap3d, wgs84 = _geodesy()
        u, v, w = pymap3d.enu2uvw(east, north, up, lat0, lon0, deg=False)
        x0, y0, z0 = self._origin()
        lat, lon, height = pymap3d.ecef2geodetic(x0 + float(u), y0 + float(v), z0 + float(w), ell=wgs84, deg=False)
        return float(lat), float(lon), float(height)

    def aer(self, lat: float, lon: float, height: float, observer: Vec3 = (0.0, 0.0, 0.0)) -> Vec3:
        """Azimuth (radians clockwise from true north, in [0, 2π)), elevation (radians above the observer's
        local horizontal, the plane normal to the ellipsoid there) and slant range (metres) of a place (radians,
        metres above the ellipsoid), seen from the world point ``observer`` (default the site's point).

        The ENU vector at the observer's own geodetic position is pymap3d's; the angles are its atan2s.
        (pymap3d's ``enu2aer`` rounds ENU components under 1 mm to zero "for singularity stability": that
        puts a place 100 m away at elevation 0 instead of −0.00045°, the Earth's curvature.)"""
        if observer == (0.0, 0.0, 0.0):
            east, north, up = self.to_enu(lat, lon, height)
        else:
            lat0, lon0, h0 = self.to_geodetic(observer)
            here = Site(math.degrees(lat0), math.degrees(lon0), h0, 0.0)
            east, north, up = here.to_enu(lat, lon, height)
        horizontal = math.hypot(east, north)
        return math.atan2(east, north) % math.tau, math.atan2(up, horizontal), math.hypot(horizontal, up)

    def with_orientation(self, heading_deg: float, level_deg: tuple[float, float] | None = None) -> Site:
        """This site with another heading (and level, when given)."""
        return Site(
            self.lat_deg,
            self.lon_deg,
            self.height_m,
            heading_deg,
            self.level_deg if level_deg is None else level_deg,
            self.geoid_separation_m,
        )


def _apply(m: Matrix3, v: Vec3) -> Vec3:
    return (
        m[0][0] * v[0] + m[0][1] * v[1] + m[0][2] * v[2],
        m[1][0] * v[0] + m[1][1] * v[1] + m[1][2] * v[2],
        m[2][0] * v[0] + m[2][1] * v[1] + m[2][2] * v[2],
    )
