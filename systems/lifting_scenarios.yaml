# Lifting-station scenarios (schema: systems.lifting_station.LiftingStationConfig).
# Load one with LoadLiftingStationConfig("Defaults") or ("WithCameras"). Omitted fields take
# their defaults: the floating hand, SAP + point contact at dt 10 ms, no objects (the episode
# runner fills in the pre-grasp's scene, palm pose and finger joints).

# Fast evaluation: no cameras, nothing rendered.
Defaults:
  station:
    hand: floating

# The paper's vision setting: three RGB-D cameras around the table, 120 degrees apart,
# 0.55 m from the table centre and 0.4 m above the top, all looking at (0, 0, 0.05)
# (poses from systems.cameras.DefaultCameras: image +y points down). 160x120 px, 45 deg
# vertical field of view, VTK (headless EGL). The point cloud keeps 1024 points inside a
# 40 x 40 x 41 cm box above the table centre and drops everything within 5 mm of the top.
WithCameras:
  station:
    hand: floating
  cameras:
  - name: camera0
    width: 160
    height: 120
    focal: !FovDegrees { y: 45.0 }
    renderer_name: vtk
    renderer_class: RenderEngineVtk
    depth: true
    X_PB:
      base_frame: world
      translation: [0.55, 0.0, 0.4]
      rotation: !Rpy { deg: [-122.4712, 0.0, 90.0] }
  - name: camera1
    width: 160
    height: 120
    focal: !FovDegrees { y: 45.0 }
    renderer_name: vtk
    renderer_class: RenderEngineVtk
    depth: true
    X_PB:
      base_frame: world
      translation: [-0.275, 0.476314, 0.4]
      rotation: !Rpy { deg: [-122.4712, 0.0, -150.0] }
  - name: camera2
    width: 160
    height: 120
    focal: !FovDegrees { y: 45.0 }
    renderer_name: vtk
    renderer_class: RenderEngineVtk
    depth: true
    X_PB:
      base_frame: world
      translation: [-0.275, -0.476314, 0.4]
      rotation: !Rpy { deg: [-122.4712, 0.0, -30.0] }
  # For pictures only (apps/plan_and_lift.py --png): farther back and higher, so that the
  # lifted hand and any dropped object stay in the frame; never fused, rendered on demand.
  overview_cameras:
  - name: overview
    width: 320
    height: 240
    focal: !FovDegrees { y: 50.0 }
    renderer_name: vtk
    renderer_class: RenderEngineVtk
    depth: false
    X_PB:
      base_frame: world
      translation: [0.42, -0.42, 0.42]
      rotation: !Rpy { deg: [-116.023499, 0.0, 45.0] }
  point_cloud:
    num_points: 1024
    workspace_lower: [-0.2, -0.2, -0.01]
    workspace_upper: [0.2, 0.2, 0.4]
    table_margin: 0.005
    voxel_size: 0.004
