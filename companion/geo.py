"""Flat-earth conversions about home, the one place metres become degrees (the SITL's
positions, the companion's downloaded mission).

North/east offsets in metres from home <-> latitude/longitude in degrees, on the WGS-84
equatorial radius (the frame companion.config bounds to MAX_DISTANCE_M of home).
"""

from __future__ import annotations

import math

EARTH_RADIUS_M = 6378137.0


def ned_to_global(north_m: float, east_m: float, home_lat_deg: float, home_lon_deg: float) -> tuple[float, float]:
    """Flat-earth NED offset from home -> latitude, longitude in degrees."""
    lat = home_lat_deg + math.degrees(north_m / EARTH_RADIUS_M)
    lon = home_lon_deg + math.degrees(east_m / (EARTH_RADIUS_M * math.cos(math.radians(home_lat_deg))))
    return lat, lon


def global_to_ned(lat_deg: float, lon_deg: float, home_lat_deg: float, home_lon_deg: float) -> tuple[float, float]:
    """Latitude, longitude in degrees -> flat-earth north, east offset from home in m
    (the inverse of :func:`ned_to_global`)."""
    north = math.radians(lat_deg - home_lat_deg) * EARTH_RADIUS_M
    east = math.radians(lon_deg - home_lon_deg) * EARTH_RADIUS_M * math.cos(math.radians(home_lat_deg))
    return north, east
