"""Unit conversions, defined once for the whole system (worker, model, bench, backend).

SI is used everywhere inside (rad/s, m/s, K, W, N m) and in the MDF4 recording; these factors
convert to and from the units operators read (rpm, km/h, degC, kW). Multiply a value in the
unit named first by the factor: ``speed_rpm = omega_rad_s * RPM_PER_RAD_S``.
"""

from __future__ import annotations

import math

RAD_S_PER_RPM = math.pi / 30.0  # 1 rpm = 2 pi rad / 60 s
RPM_PER_RAD_S = 30.0 / math.pi
KMH_PER_MPS = 3.6  # 1 m/s = 3600 m / 1000 s
MPS_PER_KMH = 1.0 / 3.6
ZERO_C_K = 273.15  # 0 degC in kelvin
W_PER_KW = 1000.0
NS_PER_MS = 1_000_000
NS_PER_S = 1_000_000_000
BYTES_PER_MIB = 1 << 20  # 1 MiB, the unit of the bench YAML's free-space figures


def rpm_to_rad_s(rpm: float) -> float:
    return rpm * RAD_S_PER_RPM


def rad_s_to_rpm(omega_rad_s: float) -> float:
    return omega_rad_s * RPM_PER_RAD_S


def c_to_k(temp_c: float) -> float:
    return temp_c + ZERO_C_K


def k_to_c(temp_k: float) -> float:
    return temp_k - ZERO_C_K
