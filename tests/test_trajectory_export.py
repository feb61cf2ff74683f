"""The exported joint trajectory: the default run's export replays to a lift, its file
matches the documented schema, and bad files and trajectories past a limit are refused; a
run with closed-loop acquisition exports its closing leg and replays to the same outcome.

The default run starts from the Default scenario's saved proposals
(``tests/data/default_pregrasps.yaml``), so only the reach planning and one arm trial are
simulated (about a minute); the replays and the checks reuse its file.
"""

import csv
import json
import warnings
from pathlib import Path

import jsonschema
import numpy as np
import pytest

from mgdrake.pipeline.acquire import AcquisitionWarning
from mgdrake.pipeline.replay import ReplayTrajectory
from mgdrake.pipeline.run import LoadPipelineScenario, RunPipeline
from mgdrake.planning.driver_joints import (
    DefaultDriverJoints,
    JointLimitError,
    LoadDriverJointsConfig,
    RobotPlant,
)
from mgdrake.planning.execute import PlaybackTimes
from mgdrake.planning.joint_trajectory import (
    SCHEMA_FILE,
    LoadJointTrajectory,
    TrajectoryFileError,
)
from systems.success_monitor import SUCCESS_HEIGHT

from conftest import LoadApp

plan_and_lift = LoadApp("plan_and_lift")
replay = LoadApp("replay")

DEFAULT_PREGRASPS = Path(__file__).with_name("data") / "default_pregrasps.yaml"
UR10E_JOINTS = ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
                "wrist_2_joint", "wrist_3_joint"]
# The replay plays the run's own commands at the same instants: the palm follows the
# commanded arm joints within the PD tracking of a run (4.2 mm at most on this one).
PALM_TRACKING_BOUND_MM = 10.0


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """(trajectory file, the run's report) of the default job with --trajectory."""
    out = tmp_path_factory.mktemp("export")
    report, trajectory = out / "run.json", out / "run_trajectory.json"
    code = plan_and_lift.main(["--pregrasps", str(DEFAULT_PREGRASPS), "--report", str(report),
                               "--trajectory", str(trajectory)])
    assert code == 0, "the default job must lift both objects"
    return trajectory, json.loads(report.read_text())


def test_the_default_runs_export_round_trips_through_replay_to_a_lift(exported, tmp_path):
    trajectory, run = exported
    info = run["trajectory"]
    assert info["files"] == [str(trajectory), str(trajectory.with_suffix(".csv"))]
    # Exporting adds under a second: the conversion and checks, and writing both files.
    assert run["timings_s"]["export"] + info["write_s"] < 1.0
    report, html = tmp_path / "replay.json", tmp_path / "replay.html"
    assert replay.main([str(trajectory), "--report", str(report), "--html", str(html),
                        "--trials", "1", "--friction", "1.0,1.0", "--pose-noise-mm", "2"]) == 0
    assert html.read_text().startswith("<!DOCTYPE html>")
    data = json.loads(report.read_text())
    assert {"commit", "dirty", "machine", "date"} <= set(data["provenance"])
    # The perturbed trial is evaluate.py's protocol with the ranges given.
    moved = data["trials"][0]["perturbation"]
    assert moved["friction"] == [1.0, 1.0]
    assert 0 < max(np.hypot(*offset) for offset in moved["offsets_m"]) <= 0.002
    assert data["success"]
    heights = data["object_heights_m"]
    assert min(heights.values()) >= SUCCESS_HEIGHT
    # Open-loop, unperturbed, the replay is the run again.
    np.testing.assert_allclose(list(heights.values()),
                               list(run["object_heights_m"].values()), atol=1e-3)
    assert data["palm_tracking_error_mm"]["max"] < PALM_TRACKING_BOUND_MM


def test_the_file_validates_against_its_documented_schema(exported):
    trajectory, run = exported
    data = json.loads(trajectory.read_text())
    jsonschema.validate(data, json.loads(SCHEMA_FILE.read_text()))
    names = data["joint_names"]
    assert names[:data["arm_joints"]] == UR10E_JOINTS
    assert len(names) == 6 + 20 and "rh_FFJ0" in names and "rh_LFJ5" in names
    assert [p["name"] for p in data["phases"]] == ["approach", "close", "lift"]
    assert len(data["points"]) == run["trajectory"]["points"]
    assert data["scene"]["objects"][0]["name"] == "cube"
    with trajectory.with_suffix(".csv").open() as f:
        rows = list(csv.reader(f))
    assert rows[0][:3] == ["time_from_start", "phase", "shoulder_pan_joint"]
    assert len(rows) == 1 + len(data["points"])
    assert {r[1] for r in rows[1:]} == {"approach", "close", "lift"}
    # The coupled distal pair is one driver joint: our J1 and J0 (= J1) summed.
    loaded = LoadJointTrajectory(trajectory)
    _, hand = DefaultDriverJoints().ToActuators(loaded.positions)
    ff_j1 = DefaultDriverJoints().HandActuatorNames().index("FFJ1")
    np.testing.assert_allclose(loaded.positions[:, names.index("rh_FFJ0")], 2 * hand[:, ff_j1])


def test_resampling_for_servoj_passes_through_every_point_within_the_speed_limits(exported):
    loaded = LoadJointTrajectory(exported[0])
    rate = 500.0  # UR RTDE servoJ
    times, positions = loaded.Resample(rate)
    assert times[0] == 0.0 and times[-1] == pytest.approx(loaded.duration_s, abs=1e-6)
    k = np.round(loaded.times_s * rate).astype(int)
    on_grid = np.abs(times[k] - loaded.times_s) < 1e-9
    assert on_grid.sum() > len(k) // 2  # the reach's 10 ms points and the 20 ms ones
    np.testing.assert_allclose(positions[k[on_grid]], loaded.positions[on_grid], atol=1e-9)
    speeds = np.abs(np.diff(positions[:, :6], axis=0)) * rate
    limits = [j.max_velocity for j in LoadDriverJointsConfig().arm]
    assert (speeds.max(axis=0) <= limits).all()


def test_a_trajectory_past_a_joint_limit_is_refused_with_the_joint_time_and_limit(
        exported, tmp_path, capsys):
    trajectory, _ = exported
    loaded = LoadJointTrajectory(trajectory)
    config = LoadDriverJointsConfig()
    loaded.CheckLimits(config)  # the exported run is within every limit
    names = loaded.joint_names
    beyond = loaded.positions.copy()
    k = len(beyond) // 2
    beyond[k:, names.index("rh_FFJ0")] = 3.3  # the coupled pair's range is [0, 3.142]
    loaded.positions = beyond
    with pytest.raises(JointLimitError, match=rf"rh_FFJ0 at t = {loaded.times_s[k]:.3f} s: "
                                              r"position 3\.3 rad is above its upper limit "
                                              r"3\.142 rad"):
        loaded.CheckLimits(config)
    # The whole run in a tenth of its time: the arm's limits refuse it.
    fast = LoadJointTrajectory(trajectory)
    fast.times_s = fast.times_s / 10
    with pytest.raises(JointLimitError, match=r"_joint at t = [0-9.]+ s: (speed|acceleration) "
                                              r".* is above its limit"):
        fast.CheckLimits(config)
    # The replay refuses such a file too, with one clear line.
    data = json.loads(trajectory.read_text())
    data["points"][k]["positions"][names.index("elbow_joint")] = 3.5
    bad = tmp_path / "beyond.json"
    bad.write_text(json.dumps(data))
    assert replay.main([str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("replay: error: elbow_joint at t = ") and "3.1416 rad" in err


@pytest.mark.parametrize("damage", ["truncated", "not_json", "no_points", "short_point",
                                    "time_backwards", "nan", "other_format", "missing"])
def test_a_truncated_or_malformed_file_is_a_clear_error(exported, tmp_path, capsys, damage):
    trajectory, _ = exported
    text = trajectory.read_text()
    data = json.loads(text)
    path = tmp_path / "damaged.json"
    if damage == "truncated":
        path.write_text(text[:len(text) // 2])
    elif damage == "not_json":
        path.write_text("joint_names: [a, b]\n")
    elif damage == "missing":
        path = tmp_path / "nowhere.json"
    else:
        if damage == "no_points":
            del data["points"]
        elif damage == "short_point":
            data["points"][3]["positions"].pop()
        elif damage == "time_backwards":
            data["points"][5]["time_from_start"] = 0.0
        elif damage == "nan":
            data["points"][7]["velocities"][2] = float("nan")
        elif damage == "other_format":
            data["format"] = "ros.trajectory_msgs"
        path.write_text(json.dumps(data))
    with pytest.raises(TrajectoryFileError):
        LoadJointTrajectory(path)
    assert replay.main([str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("replay: error: ") and err.count("\n") == 1
    assert "Traceback" not in err


def test_the_driver_joints_cover_the_models_actuators_within_its_ranges():
    plant, joints = RobotPlant(), DefaultDriverJoints()
    config = LoadDriverJointsConfig()
    assert joints.names[:6] == UR10E_JOINTS and len(joints.names) == 26
    for joint in config.joints:
        model = [plant.GetJointByName(name) for name in joint.model_joints]
        # The driver's range is the model's (summed over a coupled pair), to rounding.
        assert joint.lower == pytest.approx(sum(j.position_lower_limits()[0] for j in model),
                                            abs=1e-3), joint.name
        assert joint.upper == pytest.approx(sum(j.position_upper_limits()[0] for j in model),
                                            abs=1e-3), joint.name
    rng = np.random.default_rng(0)
    values = rng.uniform(-1, 1, (4, 26))
    np.testing.assert_allclose(joints.FromActuators(*joints.ToActuators(values)), values)


@pytest.mark.parametrize("mode", ["look_again", "look_first"])
def test_a_run_with_closed_loop_acquisition_exports_its_closing_leg_and_replays(tmp_path, mode):
    # The default scene's saved proposals, the first reachable one, no cameras in the lift:
    # the cameras look once (after the approach, or at its approach pose), the pre-grasp is
    # re-solved and the closing leg re-planned, or the rest of the reach shifted onto it
    # (about 15 s, the replay 5 s).
    scenario = LoadPipelineScenario("Default", text=f"""{{
        proposal: {{pregrasps: {DEFAULT_PREGRASPS}}}, selection: {{arm_trials: 0}},
        lift: {{cameras: false, object_poses: privileged}},
        acquisition: {{mode: {mode}}}}}""")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AcquisitionWarning)
        report = RunPipeline(scenario, export_trajectory=True, progress=lambda line: None)
    outcome, trajectory = report.outcome, report.trajectory
    assert report.trials[0].acquisition["solved"] and trajectory is not None, report.error
    closing = outcome.closing_leg
    path, _ = trajectory.Save(tmp_path / "acquired.json")
    data = json.loads(path.read_text())
    jsonschema.validate(data, json.loads(SCHEMA_FILE.read_text()))
    loaded = LoadJointTrajectory(path)
    assert [p.name for p in loaded.phases] == ["approach", "closing_leg", "close", "lift"]
    leg = loaded.PhaseOf("closing_leg")
    assert leg.start_s == pytest.approx(closing.start_s)
    assert leg.end_s == pytest.approx(closing.end_s)
    # The leg's points are the closing path the second diagram played, where it sampled it.
    rows = [k for k, name in enumerate(loaded.PointPhases()) if name == "closing_leg"]
    assert len(rows) == len(PlaybackTimes(closing.timed.duration, start_time=closing.start_s))
    joints = DefaultDriverJoints()
    np.testing.assert_allclose(
        loaded.positions[rows[-1]],
        joints.FromPlant(closing.planning, closing.timed.Position(closing.timed.duration)),
        atol=1e-12)
    loaded.CheckLimits(LoadDriverJointsConfig())
    replayed = ReplayTrajectory(loaded)
    # Open-loop, the replay is the run again: the same outcome, the objects' rise from
    # their start (the run's success monitor starts again in its second diagram) the same
    # to 1e-4 m (5e-7 to 1.2e-5 m measured).
    assert replayed.success == outcome.success
    np.testing.assert_allclose(list(replayed.object_heights_m.values()),
                               outcome.heights_m[-1], atol=1e-4)
    assert replayed.palm_tracking_error_mm["max"] < PALM_TRACKING_BOUND_MM
