"""The exported joint trajectory: one run's timed joint targets, as JSON and as CSV.

``JointTrajectory`` holds what a real cell needs to play a run and what the simulation
needs to replay it: the driver joints' names (``mgdrake.planning.driver_joints``), timed
points (positions and velocities), the phases (approach, closed-loop acquisition's
closing leg when it ran, close, lift, with how to interpolate between their points) and the scene the run was planned in. The format is
``docs/TRAJECTORY_FORMAT.md``; ``joint_trajectory.schema.json`` (beside this file) is its
JSON Schema, which ``LoadJointTrajectory`` checks before the checks a schema cannot state
(lengths, time order, finite numbers).
"""

import csv
import itertools
import json
import math
from dataclasses import asdict, dataclass, field
from functools import cache
from pathlib import Path

import jsonschema
import numpy as np

from mgdrake.errors import MgdrakeError, ScenarioError
from mgdrake.planning.driver_joints import DriverJointsConfig, JointLimitError
from mgdrake.scene import TabletopScene

FORMAT = "mgdrake.joint_trajectory"
VERSION = 1
SCHEMA_FILE = Path(__file__).with_name("joint_trajectory.schema.json")
PHASES = ("approach", "closing_leg", "close", "lift")  # closing_leg: only where it ran
# The reach and the closing leg are dense samplings of smooth paths (interpolate them
# cubically, with the velocities); the controller's targets are held from one control
# period to the next.
INTERPOLATIONS = {"approach": "cubic", "closing_leg": "cubic", "close": "hold",
                  "lift": "hold"}


class TrajectoryFileError(MgdrakeError, ValueError):
    """A trajectory file is missing, truncated, or does not match the format."""


@dataclass
class Phase:
    """One phase of the run.

    Attributes:
        name: "approach" (the reach and its settle), "closing_leg" (closed-loop
            acquisition's closing leg and its settle), "close" (the fingers close on the
            objects) or "lift" (the lift and the hold at the top).
        start_s, end_s: its span [s].
        interpolation: "cubic" (Hermite, from positions and velocities) or "hold" (each
            point's targets hold until the next point).
    """

    name: str
    start_s: float
    end_s: float
    interpolation: str


@dataclass
class JointTrajectory:
    """Timed joint targets of the arm and the hand.

    Attributes:
        joint_names: the driver joints (the arm's first).
        arm_joints: how many of them are the arm's.
        times_s: (N,) each point's time from the start [s], increasing.
        positions: (N, J) targets [rad].
        velocities: (N, J) target velocities [rad/s].
        phases: approach, closing_leg (where acquisition ran), close, lift.
        control_rate_hz: the controller's rate (the close and lift points') [Hz].
        scene: the scene the run was planned in.
        provenance: the code version and run that made it.
    """

    joint_names: list[str]
    arm_joints: int
    times_s: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    phases: list[Phase]
    control_rate_hz: float
    scene: TabletopScene
    provenance: dict = field(default_factory=dict)

    @property
    def duration_s(self) -> float:
        return float(self.phases[-1].end_s)

    def PhaseOf(self, name: str) -> Phase:
        return next(p for p in self.phases if p.name == name)

    def PointPhases(self) -> list[str]:
        """Each point's phase name."""
        starts = np.array([p.start_s for p in self.phases])
        index = np.searchsorted(starts, self.times_s + 1e-9, side="right") - 1
        return [self.phases[max(k, 0)].name for k in index]

    def ToJson(self) -> dict:
        """The file's content (``docs/TRAJECTORY_FORMAT.md``)."""
        return {
            "format": FORMAT, "version": VERSION,
            "joint_names": list(self.joint_names), "arm_joints": self.arm_joints,
            "control_rate_hz": self.control_rate_hz,
            "phases": [asdict(p) for p in self.phases],
            "points": [{"time_from_start": float(t), "positions": q.tolist(),
                        "velocities": v.tolist()}
                       for t, q, v in zip(self.times_s, self.positions, self.velocities)],
            "scene": asdict(self.scene),
            "provenance": self.provenance,
        }

    def CheckLimits(self, config: DriverJointsConfig) -> None:
        """Checks every point against the driver joints' ranges, speeds and accelerations.

        A joint's speed is the larger of its target velocity and its targets' change over
        the time to the next point (a held target steps); its acceleration is the change of
        its target velocity over that time.

        Raises:
            JointLimitError: the first violation found, naming the joint, the time and the
                limit.
            TrajectoryFileError: the trajectory's joints are not the config's.
        """
        joints = config.joints
        if [j.name for j in joints] != list(self.joint_names):
            raise TrajectoryFileError(f"the trajectory's joints {self.joint_names} are not "
                                      f"the driver joints {[j.name for j in joints]}")
        dt = np.diff(self.times_s)[:, None]
        speed = np.abs(self.velocities)
        speed[:-1] = np.maximum(speed[:-1], np.abs(np.diff(self.positions, axis=0)) / dt)
        acceleration = np.abs(np.diff(self.velocities, axis=0)) / dt
        tolerance = 1e-6  # rounding of the limits and of the path's derivatives
        for k, joint in enumerate(joints):
            checks = [(self.positions[:, k] < joint.lower - tolerance, self.positions[:, k],
                       f"below its lower limit {joint.lower:g} rad", "position", "rad"),
                      (self.positions[:, k] > joint.upper + tolerance, self.positions[:, k],
                       f"above its upper limit {joint.upper:g} rad", "position", "rad")]
            if joint.max_velocity is not None:
                checks.append((speed[:, k] > joint.max_velocity + tolerance, speed[:, k],
                               f"above its limit {joint.max_velocity:g} rad/s", "speed",
                               "rad/s"))
            if joint.max_acceleration is not None:
                checks.append((acceleration[:, k] > joint.max_acceleration + tolerance,
                               acceleration[:, k],
                               f"above its limit {joint.max_acceleration:g} rad/s^2",
                               "acceleration", "rad/s^2"))
            for bad, values, limit, what, unit in checks:
                if bad.any():
                    i = int(np.argmax(bad))
                    raise JointLimitError(
                        f"{joint.name} at t = {self.times_s[i]:.3f} s: {what} "
                        f"{values[i]:.4g} {unit} is {limit} (the limits: "
                        f"mgdrake/planning/driver_joints.yaml)")

    def CubicPhases(self) -> list[tuple[Phase, np.ndarray]]:
        """Each cubic phase (the approach, the closing leg) and its points (a mask)."""
        return [(p, (self.times_s >= p.start_s - 1e-9) & (self.times_s < p.end_s - 1e-9))
                for p in self.phases if p.interpolation == "cubic"]

    def Resample(self, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
        """The targets every 1/rate_hz seconds, interpolated as each phase says (e.g. 500 Hz
        for UR RTDE ``servoJ``).

        A cubic phase (the approach, the closing leg) is a cubic Hermite spline through its
        points' positions and velocities, its last point held to the next phase's start;
        the close and lift points are joined linearly: held at a higher rate, their targets
        would step every control period (at 500 Hz, ten times the speeds the limits were
        checked at).

        Returns:
            (times (M,) [s], positions (M, J) [rad]), from 0 to the lift phase's end.
        """
        from scipy.interpolate import CubicHermiteSpline  # deferred: only for resampling
        times = np.arange(0.0, self.duration_s + 0.5 / rate_hz, 1.0 / rate_hz)
        positions = np.empty((len(times), len(self.joint_names)))
        held = np.ones(len(self.times_s), dtype=bool)
        sampled = np.ones(len(times), dtype=bool)
        for phase, rows in self.CubicPhases():
            spline = CubicHermiteSpline(self.times_s[rows], self.positions[rows],
                                        self.velocities[rows])
            inside = (times >= phase.start_s - 1e-9) & (times < phase.end_s - 1e-9)
            positions[inside] = spline(np.minimum(times[inside], self.times_s[rows][-1]))
            held &= ~rows
            sampled &= ~inside
        for k in range(positions.shape[1]):
            positions[sampled, k] = np.interp(times[sampled], self.times_s[held],
                                              self.positions[held, k])
        return times, positions

    def Save(self, path: Path) -> tuple[Path, Path]:
        """Writes ``path`` (JSON) and the same points as CSV beside it (``.csv``).

        Returns:
            (the JSON file, the CSV file).
        """
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(self.ToJson()))
        csv_path = path.with_suffix(".csv")
        with csv_path.open("w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(["time_from_start", "phase", *self.joint_names,
                             *(f"{n}.velocity" for n in self.joint_names)])
            for t, phase, q, v in zip(self.times_s, self.PointPhases(), self.positions,
                                      self.velocities):
                writer.writerow([repr(float(t)), phase, *map(repr, q.tolist()),
                                 *map(repr, v.tolist())])
        return path, csv_path


@cache
def _Schema() -> dict:
    return json.loads(SCHEMA_FILE.read_text())


def ValidateTrajectoryJson(data: object, *, where: str = "the trajectory") -> None:
    """Checks JSON data against the format's schema and the checks it cannot state.

    Raises:
        TrajectoryFileError: what is wrong, and where in the file.
    """
    try:
        jsonschema.validate(data, _Schema())
    except jsonschema.ValidationError as e:
        at = "/".join(str(p) for p in e.absolute_path) or "the top level"
        raise TrajectoryFileError(f"{where} does not match the joint trajectory format "
                                  f"(docs/TRAJECTORY_FORMAT.md) at {at}: {e.message}") from e
    n = len(data["joint_names"])
    if data["arm_joints"] > n:
        raise TrajectoryFileError(f"{where}: arm_joints {data['arm_joints']} exceeds the "
                                  f"{n} joint names")
    previous = -math.inf
    for k, point in enumerate(data["points"]):
        for key in ("positions", "velocities"):
            values = point[key]
            if len(values) != n:
                raise TrajectoryFileError(f"{where}: point {k} has {len(values)} {key} for "
                                          f"{n} joints")
            if not all(math.isfinite(x) for x in values):
                raise TrajectoryFileError(f"{where}: point {k} has a non-finite {key[:-1]}")
        t = point["time_from_start"]
        if not math.isfinite(t) or t <= previous:
            raise TrajectoryFileError(f"{where}: point {k}'s time_from_start {t} does not "
                                      f"increase")
        previous = t
    phases = data["phases"]
    for a, b in itertools.pairwise(phases):
        if not a["start_s"] <= a["end_s"] == b["start_s"] <= b["end_s"]:
            raise TrajectoryFileError(f"{where}: the phases must follow one another "
                                      f"(approach, closing_leg, close, lift; each ending "
                                      f"where the next starts)")
    times = [p["time_from_start"] for p in data["points"]]
    if times[0] != phases[0]["start_s"] or times[-1] > phases[-1]["end_s"] + 1e-9:
        raise TrajectoryFileError(f"{where}: the points must start where the approach "
                                  f"starts and end by the lift phase's end")
    starts = [p["start_s"] for p in phases] + [math.inf]
    for k, phase in enumerate(phases):
        count = sum(starts[k] <= t < starts[k + 1] for t in times)
        if count < (2 if INTERPOLATIONS[phase["name"]] == "cubic" else 1):
            raise TrajectoryFileError(f"{where}: it needs two points or more in each cubic "
                                      f"phase and one or more in each other "
                                      f"('{phase['name']}' has {count})")


def TrajectoryFromJson(data: dict, *, where: str = "the trajectory") -> JointTrajectory:
    """A ``JointTrajectory`` from validated JSON data.

    Raises:
        TrajectoryFileError: the data does not match the format.
    """
    ValidateTrajectoryJson(data, where=where)
    try:
        scene = TabletopScene.from_yaml(json.dumps(data["scene"]))
    except ScenarioError as e:
        raise TrajectoryFileError(f"{where}: its scene block: {e}") from e
    points = data["points"]
    return JointTrajectory(
        joint_names=list(data["joint_names"]), arm_joints=int(data["arm_joints"]),
        times_s=np.array([p["time_from_start"] for p in points], dtype=float),
        positions=np.array([p["positions"] for p in points], dtype=float),
        velocities=np.array([p["velocities"] for p in points], dtype=float),
        phases=[Phase(**p) for p in data["phases"]],
        control_rate_hz=float(data["control_rate_hz"]), scene=scene,
        provenance=dict(data.get("provenance", {})))


def LoadJointTrajectory(path: Path) -> JointTrajectory:
    """Reads and checks a trajectory file.

    Raises:
        TrajectoryFileError: it is missing, unreadable, not JSON (e.g. truncated), or does
            not match the format.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise TrajectoryFileError(f"cannot read the trajectory file {path}: "
                                  f"{e.strerror or e}") from e
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise TrajectoryFileError(f"{path} is not valid JSON (truncated or damaged?): "
                                  f"{e.msg} at line {e.lineno}, column {e.colno}") from e
    return TrajectoryFromJson(data, where=str(path))

