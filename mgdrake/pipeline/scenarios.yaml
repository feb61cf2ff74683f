# Named pipeline scenarios (schema: mgdrake.pipeline.run.PipelineScenario). Load one with
# LoadPipelineScenario("Default"), or `apps/plan_and_lift.py --scenario_name NAME`; override
# fields with --scenario_text '{selection: {arm_trials: 0}}'. Omitted fields take the
# dataclasses' defaults, which are the only place a default is defined.

# The main job: a cube and a cylinder, DFC proposals started from diffusion samples, arm
# trials, the model-based lift with the three RGB-D cameras, on the objects' poses as the
# cameras estimate them.
Default: {}

# Three random training objects (DFC gets the larger budget for more than two objects).
# Batches are drawn until two candidates lift, up to three are tried on the arm, and a second
# round follows where every arm trial drops an object: at these settings three objects lift
# 56 % end to end on ten untuned scenes (benchmarks/RESULTS.md, "Three objects"); one round
# of single-candidate batches lifted 30 % on ten others.
ThreeObjects:
  scene:
    num_objects: 3
  proposal:
    min_lifting: 2
  selection:
    arm_trials: 3
    rounds: 2

# The vision student lifts, from the cameras' fused point cloud.
Vision:
  lift:
    controller: policy
    cameras: true

# The end-to-end evaluation's pipeline (apps/evaluate.py --end-to-end): no cameras (10x
# faster), so the controller reads the simulation's object poses.
EndToEnd:
  lift:
    cameras: false
    object_poses: privileged

# The first reachable candidate, executed untried: no arm trials, one proposal round, no
# cameras (the transfer benchmark, benchmarks/bench_transfer.py).
FirstReachable:
  selection:
    arm_trials: 0
    rounds: 1
  lift:
    cameras: false
    object_poses: privileged
