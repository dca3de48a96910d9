r"""Timing laws and paths: the desired task motion :math:`r_d(t)` of the seed.

A trajectory is a path :math:`r(s)` with its derivatives :math:`r'(s)`, :math:`r''(s)`,
and a timing law :math:`s(t)` with :math:`\dot s, \ddot s`. The chain rule gives

.. math::

    r_d = r(s), \qquad \dot r_d = r'(s)\,\dot s, \qquad
    \ddot r_d = r'(s)\,\ddot s + r''(s)\,\dot s^2

(the seed's printed circle formula drops the :math:`\dot s^2` term; this is the right one).
A new path is one small class with ``r``, ``dr``, ``ddr``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from redres_core.errors import ConfigError
from redres_core.law import Reference
from redres_core.model import FloatArray, Robot
from redres_core.params import param_float


class Path(Protocol):
    """A geometric path r(s), s in [0, 1], in task coordinates [m]."""

    def r(self, s: float) -> FloatArray:
        """Position r(s) [m]."""

    def dr(self, s: float) -> FloatArray:
        """First derivative dr/ds [m]."""

    def ddr(self, s: float) -> FloatArray:
        """Second derivative d^2r/ds^2 [m]."""


@dataclass(frozen=True)
class CubicTiming:
    r"""Cubic rest-to-rest timing law over a duration T [s].

    .. math::

        \sigma = t/T,\quad s = 3\sigma^2 - 2\sigma^3,\quad
        \dot s = \frac{6\sigma - 6\sigma^2}{T},\quad \ddot s = \frac{6 - 12\sigma}{T^2}

    on the half-open interval :math:`0 \le t < T`; the path rests at its start before 0,
    :math:`(s, \dot s, \ddot s) = (0, 0, 0)`, and holds at its end from T on,
    :math:`(1, 0, 0)`.

    Sampling on the step grid (docs/design.md, "Sampling the reference"): the plant holds
    the torque computed from the sample at :math:`t_i` over :math:`[t_i, t_{i+1})`, so a
    sample stands for the interval that starts at its time. Each end of the motion
    belongs to the interval it starts: t = 0 is the start of the motion,
    :math:`(0, 0, 6/T^2)` (the feed-forward of the first step), and t = T is the hold,
    :math:`(1, 0, 0)`. s and s' are continuous at both ends; only s'' jumps there (a
    rest-to-rest cubic), and the jump is taken at the first sample of the new interval.
    """

    T: float

    def __call__(self, t: float) -> tuple[float, float, float]:
        """Return (s [-], s' [1/s], s'' [1/s^2]) at time t [s] (intervals [0, T), [T, inf))."""
        if t < 0.0:
            return 0.0, 0.0, 0.0
        if t >= self.T:
            return 1.0, 0.0, 0.0
        x = t / self.T
        return (3.0 * x * x - 2.0 * x**3, (6.0 * x - 6.0 * x * x) / self.T,
                (6.0 - 12.0 * x) / (self.T * self.T))


@dataclass(frozen=True)
class LinearPath:
    """Straight segment r(s) = start + s (end - start) [m]."""

    start: FloatArray
    end: FloatArray
    #: end - start [m], computed once (not an argument, not compared)
    _delta: FloatArray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_delta", self.end - self.start)

    def r(self, s: float) -> FloatArray:
        return self.start + s * self._delta

    def dr(self, s: float) -> FloatArray:
        return self._delta.copy()

    def ddr(self, s: float) -> FloatArray:
        return 0.0 * self.start


@dataclass(frozen=True)
class CircularPath:
    r"""Circle :math:`r(s) = c + \rho (\cos\phi, \sin\phi)`, :math:`\phi = \phi_0 + 2\pi n s`.

    Attributes: center c [m], radius rho [m], turns n [-], phase phi_0 [rad].
    """

    center: FloatArray
    radius: float
    turns: float = 1.0
    phase: float = 0.0

    def _angle(self, s: float) -> float:
        return self.phase + 2.0 * math.pi * self.turns * s

    def r(self, s: float) -> FloatArray:
        a = self._angle(s)
        return self.center + self.radius * np.array([math.cos(a), math.sin(a)])

    def dr(self, s: float) -> FloatArray:
        a, w = self._angle(s), 2.0 * math.pi * self.turns
        return self.radius * w * np.array([-math.sin(a), math.cos(a)])

    def ddr(self, s: float) -> FloatArray:
        a, w = self._angle(s), 2.0 * math.pi * self.turns
        return -self.radius * w * w * np.array([math.cos(a), math.sin(a)])


@dataclass(frozen=True)
class HoldPath:
    """A fixed point: r(s) = point, r' = r'' = 0 [m]."""

    point: FloatArray

    def r(self, s: float) -> FloatArray:
        return self.point.copy()

    def dr(self, s: float) -> FloatArray:
        return np.zeros_like(self.point)

    def ddr(self, s: float) -> FloatArray:
        return np.zeros_like(self.point)


@dataclass(frozen=True)
class Trajectory:
    """A path travelled along a timing law: ``sample(t) -> Reference``."""

    path: Path
    timing: CubicTiming

    def sample(self, t: float) -> Reference:
        """Desired task motion at time t [s] (chain rule, see the module docstring).

        The one sampling of the reference: the headless simulator and the trajectory node
        both call it at the step times t_i, and the sample holds on [t_i, t_{i+1})
        (:class:`CubicTiming`: t = 0 starts the motion, t = T is the hold).
        """
        s, sd, sdd = self.timing(t)
        d1 = self.path.dr(s)
        return Reference(rd=self.path.r(s), rd_dot=d1 * sd,
                         rd_ddot=d1 * sdd + self.path.ddr(s) * (sd * sd), s=s, sdot=sd)


def path_from_params(params: Mapping[str, object], robot: Robot) -> Path:
    """The path named by ``path``; linear and hold start at f(q0).

    Raises:
        ConfigError: unknown path name.
    """
    start = robot.ee_position(np.asarray(params["q0"], dtype=float))
    kind = params["path"]
    if kind == "linear":
        return LinearPath(start=start, end=np.asarray(params["linear.end"], dtype=float))
    if kind == "circular":
        return CircularPath(center=np.asarray(params["circular.center"], dtype=float),
                            radius=param_float(params, "circular.radius"),
                            turns=param_float(params, "circular.turns"),
                            phase=param_float(params, "circular.phase"))
    if kind == "hold":
        return HoldPath(point=start)
    raise ConfigError(f"unknown path '{kind}' (linear, circular, hold)", name="path")


def trajectory_from_params(params: Mapping[str, object], robot: Robot) -> Trajectory:
    """The scenario's trajectory: its path on a cubic timing law of ``duration``."""
    return Trajectory(path=path_from_params(params, robot),
                      timing=CubicTiming(T=param_float(params, "duration")))
