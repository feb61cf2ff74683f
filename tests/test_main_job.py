"""A regression guard on the product's headline: the default main job lifts every object.

``apps/plan_and_lift.py`` with no arguments runs the ``Default`` scenario (seed 0): the
model-based controller on the objects' poses as the cameras estimate them. This runs the
same scenario through ``RunPipeline`` and fails if the lift drops an object.
"""

from mgdrake.pipeline.run import LoadPipelineScenario, RunPipeline
from systems.success_monitor import SUCCESS_HEIGHT


def test_the_default_main_job_lifts_every_object():
    scenario = LoadPipelineScenario("Default")
    report = RunPipeline(scenario, progress=lambda line: None)
    assert report.stage == "done", report.error
    assert report.success, f"dropped: {report.trials[0].lost}"
    assert min(report.trials[0].object_heights_m) >= SUCCESS_HEIGHT
    assert report.trials[0].lost == ["", ""]
