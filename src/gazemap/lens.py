"""The lens models' radial functions and their inverse, apart from the camera model:
the fisheye model's distorted radius of an angle, how far each model's radius keeps
rising, and the safeguarded Newton solver that inverts a rising function.  Results that
depend only on the coefficients are cached."""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["radial_reach", "fisheye_radius", "fisheye_theta", "fisheye_theta_max", "fisheye_theta_table",
           "solve_monotone"]

Array = NDArray[np.floating]


@lru_cache(maxsize=64)
def radial_reach(coeffs: tuple[float, ...]) -> float:
    """The largest undistorted radius (normalized) up to which the radial-tangential model's
    distorted radius still rises, for coefficients ``coeffs`` (k1 k2 p1 p2 k3 k4 k5 k6,
    zeros where fewer); infinite where it rises over the whole range searched (0..20)."""
    d = np.zeros(8)
    d[: len(coeffs)] = coeffs
    k1, k2, _, _, k3, k4, k5, k6 = d
    r = np.linspace(0.0, 20.0, 40001)
    r2 = r * r
    rd = r * (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    falling = np.nonzero(np.diff(rd) <= 0)[0]
    return float(r[falling[0]]) if falling.size else float("inf")


def fisheye_radius(theta: Array, coeffs: Any) -> tuple[Array, Array]:
    """The fisheye model's distorted radius theta_d of each angle ``theta`` and its
    derivative, with coefficients ``coeffs`` (k1..k4)."""
    k1, k2, k3, k4 = coeffs
    t2 = theta * theta
    poly = 1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)))
    dpoly = 1 + t2 * (3 * k1 + t2 * (5 * k2 + t2 * (7 * k3 + t2 * 9 * k4)))
    return theta * poly, dpoly


@lru_cache(maxsize=64)
def fisheye_theta_max(coeffs: tuple[float, ...]) -> float:
    """The largest angle (rad) up to which the fisheye model's distorted radius rises."""
    theta = np.linspace(0.0, np.pi, 20001)
    _, dpoly = fisheye_radius(theta, coeffs)
    bad = np.nonzero(dpoly <= 0)[0]
    return float(theta[bad[0] - 1]) if bad.size else float(np.pi)


@lru_cache(maxsize=64)
def fisheye_theta_table(coeffs: tuple[float, ...]) -> tuple[Array, Array]:
    """theta_d(theta) of the fisheye model on 2049 angles over its range (rising)."""
    theta = np.linspace(0.0, fisheye_theta_max(coeffs), 2049)
    return fisheye_radius(theta, coeffs)[0], theta


def solve_monotone(func: Any, target: Array, upper: float) -> Array:
    """Solve ``func(x)[0] == target`` for x in [0, upper] where func rises monotonically.

    Safeguarded Newton: a bracket is kept and bisection used when a step leaves it.
    Targets beyond ``func(upper)`` give NaN.
    """
    lo = np.zeros_like(target)
    hi = np.full_like(target, upper)
    x = np.minimum(target, upper)
    for _ in range(60):
        f, df = func(x)
        err = f - target
        lo = np.where(err < 0, x, lo)
        hi = np.where(err > 0, x, hi)
        with np.errstate(divide="ignore", invalid="ignore"):
            newton = x - err / df
        inside = (newton > lo) & (newton < hi)
        x_new = np.where(inside, newton, 0.5 * (lo + hi))
        if np.all(np.abs(x_new - x) < 1e-15):
            x = x_new
            break
        x = x_new
    fmax, _ = func(np.array([upper]))
    return np.where(target <= fmax[0] + 1e-12, x, np.nan)


def fisheye_theta(theta_d: Array, coeffs: Array) -> Array:
    """The angle theta of each distorted radius ``theta_d`` under the fisheye model of
    ``coeffs`` (NaN beyond the model's range): two Newton steps from a table of the model
    (1e-7 rad off or less), settled to rounding; where they do not settle (beyond the
    range, or next to its end, where theta_d stops rising) the safeguarded solve.  A
    quarter to a third of that solve's cost on the few hundred points that tracking
    undistorts at a time."""
    table_d, table = fisheye_theta_table(tuple(np.asarray(coeffs).tolist()))

    def radius(t: Array) -> tuple[Array, Array]:
        return fisheye_radius(t, coeffs)

    x = np.interp(theta_d, table_d, table)
    with np.errstate(divide="ignore", invalid="ignore"):
        for _ in range(2):
            f, df = radius(x)
            x = np.clip(x - (f - theta_d) / df, 0.0, table[-1])
    f, _ = radius(x)
    unsettled = ~(np.abs(f - theta_d) <= 1e-12)  # NaN too
    if unsettled.any():
        x[unsettled] = solve_monotone(radius, theta_d[unsettled], float(table[-1]))
    return x
