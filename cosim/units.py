"""Unit conversions used only at the edges (scenario keys ending in `_kmh`, plots).

Inside cosim every quantity is SI: m, s, m/s, m/s^2, N, N*m, rad/s, kg.
"""

from __future__ import annotations

KMH = 1.0 / 3.6  # m/s per km/h (exact)
RPM = 2.0 * 3.141592653589793 / 60.0  # rad/s per rev/min (exact)
G = 9.80665  # m/s^2, standard gravity (ISO 80000-3)


def kmh(speed_kmh: float) -> float:
    """km/h -> m/s."""
    return speed_kmh * KMH


def to_kmh(speed_ms):
    """m/s -> km/h (works on floats and numpy arrays)."""
    return speed_ms * 3.6


def rpm(speed_rpm: float) -> float:
    """rev/min -> rad/s."""
    return speed_rpm * RPM
