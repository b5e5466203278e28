"""Taylor jets: a function of time with its exact time derivatives, through arithmetic and sin, exp, atan2...

A ``Jet`` holds a scalar function of time and its derivatives to a fixed order (forward-mode
differentiation); the functions here (``sin``, ``cos``, ``exp``, ``tanh``, ``logcosh``, ``sqrt``,
``reciprocal``, ``atan2``) and the shapes the scenarios are built from (``step``, ``step_integral``,
``bump``) take and return jets, so a flight path composed of them has velocity, acceleration and jerk
exact to rounding (``sim.kinematics`` turns them into body rates and specific force).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np


class Jet:
    """A scalar function of time and its derivatives: ``c[k]`` = d^k f / dtau^k, shape (order + 1, N).

    Arithmetic follows Leibniz's rule; functions of a jet are built recursively from their derivative
    (``_chain``), so results are exact to rounding. Mixed orders truncate to the lower one.
    """

    __slots__ = ('c',)
    __array_ufunc__ = None  # make numpy defer to the reflected operators (array * jet)

    def __init__(self, c: np.ndarray) -> None:
        self.c = np.asarray(c, dtype=float)

    @property
    def order(self) -> int:
        return self.c.shape[0] - 1

    @property
    def value(self) -> np.ndarray:
        return self.c[0]

    def deriv(self) -> Jet:
        """d/dtau as a jet of one order less."""
        return Jet(self.c[1:])

    def upto(self, order: int) -> Jet:
        return Jet(self.c[: order + 1])

    def __add__(self, other: Jet | float | np.ndarray) -> Jet:
        if isinstance(other, Jet):
            n = min(self.order, other.order)
            return Jet(self.c[: n + 1] + other.c[: n + 1])
        c = self.c.copy()
        c[0] = c[0] + other
        return Jet(c)

    __radd__ = __add__

    def __neg__(self) -> Jet:
        return Jet(-self.c)

    def __sub__(self, other: Jet | float | np.ndarray) -> Jet:
        return self + (-other)

    def __rsub__(self, other: float | np.ndarray) -> Jet:
        return (-self) + other

    def __mul__(self, other: Jet | float | np.ndarray) -> Jet:
        if not isinstance(other, Jet):
            return Jet(self.c * other)
        n = min(self.order, other.order)
        a, b = self.c, other.c
        return Jet(np.array([sum(math.comb(k, j) * a[j] * b[k - j] for j in range(k + 1))
                             for k in range(n + 1)]))

    __rmul__ = __mul__

    def __truediv__(self, other: Jet | float | np.ndarray) -> Jet:
        if isinstance(other, Jet):
            return self * reciprocal(other)
        return Jet(self.c / other)

    def __rtruediv__(self, other: float | np.ndarray) -> Jet:
        return reciprocal(self) * other


def _chain(u: Jet, f: Callable[[np.ndarray], np.ndarray], df: Callable[[Jet], Jet]) -> Jet:
    """f(u) as a jet, given f on values and df building the jet of f'(u) (chain rule, recursively)."""
    if u.order == 0:
        return Jet(f(u.c))
    derivative = df(u.upto(u.order - 1)) * u.deriv()
    return Jet(np.concatenate([f(u.c[:1]), derivative.c]))


def sin(u: Jet) -> Jet:
    return _chain(u, np.sin, cos)


def cos(u: Jet) -> Jet:
    return _chain(u, np.cos, lambda v: -sin(v))


def exp(u: Jet) -> Jet:
    return _chain(u, np.exp, exp)


def _tanh_prime(v: Jet) -> Jet:
    th = tanh(v)
    return 1.0 - th * th


def tanh(u: Jet) -> Jet:
    return _chain(u, np.tanh, _tanh_prime)


def _logcosh_value(x: np.ndarray) -> np.ndarray:
    ax = np.abs(x)
    return ax + np.log1p(np.exp(-2.0 * ax)) - math.log(2.0)


def logcosh(u: Jet) -> Jet:
    return _chain(u, _logcosh_value, tanh)


def sqrt(u: Jet) -> Jet:
    return _chain(u, np.sqrt, lambda v: 0.5 * reciprocal(sqrt(v)))


def _reciprocal_prime(v: Jet) -> Jet:
    r = reciprocal(v)
    return -(r * r)


def reciprocal(u: Jet) -> Jet:
    return _chain(u, np.reciprocal, _reciprocal_prime)


def atan2(y: Jet, x: Jet) -> Jet:
    """Four-quadrant angle of (x, y); derivative (x y' - y x') / (x^2 + y^2)."""
    n = min(y.order, x.order)
    if n == 0:
        return Jet(np.arctan2(y.c[:1], x.c[:1]))
    y0, x0 = y.upto(n - 1), x.upto(n - 1)
    derivative = (x0 * y.upto(n).deriv() - y0 * x.upto(n).deriv()) / (x0 * x0 + y0 * y0)
    return Jet(np.concatenate([np.arctan2(y.c[:1], x.c[:1]), derivative.c]))


def time_jet(tau: np.ndarray, order: int = 3) -> Jet:
    """The identity function tau -> tau as a jet."""
    tau = np.asarray(tau, dtype=float)
    c = np.zeros((order + 1, tau.size))
    c[0] = tau
    if order > 0:
        c[1] = 1.0
    return Jet(c)


def step(t: Jet, center: float, width: float) -> Jet:
    """Smooth step 0 -> 1 around ``center`` s, 10-90 % rise in 2.2 ``width`` s."""
    return 0.5 * (1.0 + tanh((t - center) / width))


def step_integral(t: Jet, center: float, width: float) -> Jet:
    """Integral of ``step`` (a smooth ramp: 0 before, tau - center after)."""
    x = (t - center) / width
    return 0.5 * ((t - center) + width * logcosh(x))


def bump(t: Jet, center: float, width: float) -> Jet:
    """Gaussian exp(-((tau - center) / width)^2 / 2)."""
    x = (t - center) / width
    return exp(-0.5 * (x * x))
