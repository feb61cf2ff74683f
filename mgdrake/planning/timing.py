"""Jerk-limited timing of a joint path with ruckig.

The community ruckig plans one rest-to-rest motion of the path parameter ``s`` from 0 to 1.
Its velocity, acceleration and jerk limits are the joint limits divided by the path's
largest derivatives (sampled densely), so every joint stays within its own limits along
the re-timed path ``q(s(t))``.
"""

from dataclasses import dataclass

import numpy as np
from ruckig import InputParameter, OutputParameter, Result, Ruckig


@dataclass
class TimedPath:
    """q(t) = path(s(t)) with s(t) tabulated at ``dt``."""

    path: object  # a Drake Trajectory over s in [path.start_time(), path.end_time()]
    t: np.ndarray
    s: np.ndarray
    s_dot: np.ndarray

    @property
    def duration(self) -> float:
        return float(self.t[-1])

    def _S(self, t: float) -> tuple[float, float]:
        t = float(np.clip(t, 0.0, self.duration))
        return float(np.interp(t, self.t, self.s)), float(np.interp(t, self.t, self.s_dot))

    def Position(self, t: float) -> np.ndarray:
        s, _ = self._S(t)
        return self.path.value(s)[:, 0]

    def Velocity(self, t: float) -> np.ndarray:
        s, s_dot = self._S(t)
        return self.path.EvalDerivative(s, 1)[:, 0] * s_dot


def TimePath(path, *, max_velocity: np.ndarray, max_acceleration: np.ndarray,
             max_jerk: np.ndarray, dt: float = 0.002, samples: int = 400) -> TimedPath:
    """Re-times a path with a jerk-limited, rest-to-rest profile of its parameter.

    Args:
        path: a Drake trajectory; its time axis is used as the path parameter.
        max_velocity, max_acceleration, max_jerk: per-joint limits (positive).
        dt: the tabulation step of s(t) [s].
        samples: path samples used to bound its derivatives.
    """
    s0, s1 = path.start_time(), path.end_time()
    grid = np.linspace(s0, s1, samples)
    d1 = np.stack([np.abs(path.EvalDerivative(s, 1)[:, 0]) for s in grid]).max(0)
    d2 = np.stack([np.abs(path.EvalDerivative(s, 2)[:, 0]) for s in grid]).max(0)
    d3 = np.stack([np.abs(path.EvalDerivative(s, 3)[:, 0]) for s in grid]).max(0)
    d1, d2, d3 = (np.maximum(d, 1e-9) for d in (d1, d2, d3))
    A, J = np.asarray(max_acceleration, float), np.asarray(max_jerk, float)
    # By the chain rule, dq/dt = q_s ds, d2q = q_s dds + q_ss ds^2 and
    # d3q = q_s ddds + 3 q_ss ds dds + q_sss ds^3. Reserving part of each joint's budget
    # for the curvature terms keeps every bound below the joint's own limit.
    v = float(np.min(np.concatenate([np.asarray(max_velocity) / d1, np.sqrt(A / (2 * d2)),
                                     np.cbrt(J / (3 * d3))])))
    a = float(np.min(np.concatenate([(A - d2 * v * v) / d1, J / (9 * d2 * v)])))
    j = float(np.min((J - 3 * d2 * v * a - d3 * v ** 3) / d1))
    otg = Ruckig(1, dt)
    inp, out = InputParameter(1), OutputParameter(1)
    inp.current_position, inp.target_position = [s0], [s1]
    inp.current_velocity = inp.current_acceleration = [0.0]
    inp.target_velocity = inp.target_acceleration = [0.0]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [v], [a], [j]
    t, s, s_dot = [0.0], [s0], [0.0]
    result = Result.Working
    while result == Result.Working:
        result = otg.update(inp, out)
        t.append(out.time)
        s.append(out.new_position[0])
        s_dot.append(out.new_velocity[0])
        out.pass_to_input(inp)
    if result != Result.Finished:
        raise RuntimeError(f"ruckig failed to time the path: {result}")
    return TimedPath(path, np.array(t), np.clip(np.array(s), s0, s1), np.array(s_dot))


def TimeLegs(path, **limits) -> TimedPath:
    """Times each segment of a composite path on its own (``TimePath``), one after another.

    For paths whose segments rest at both ends, as the reach's legs do. One profile over the
    whole path moves its parameter at one rate, so every leg took as long as the longest:
    the reach's 5 mm last leg took 6 s.

    Args:
        path: a Drake ``CompositeTrajectory`` whose segments are consecutive in time.
        **limits: ``TimePath``'s limits and settings.
    """
    parts = [TimePath(path.segment(i), **limits) for i in range(path.get_number_of_segments())]
    t, s, s_dot, end = [], [], [], 0.0
    for k, part in enumerate(parts):
        # Each part starts where the one before ended; drop the repeated sample.
        first = 0 if k == 0 else 1
        t.append(part.t[first:] + end)
        s.append(part.s[first:])
        s_dot.append(part.s_dot[first:])
        end += part.duration
    return TimedPath(path, np.concatenate(t), np.concatenate(s), np.concatenate(s_dot))
