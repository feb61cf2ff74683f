"""The diffusion pre-grasp sampler (paper Sec. II-B): point clouds in, hand pre-grasps out.

Read in pipeline order:

- ``config``: the typed ``DiffusionConfig`` (YAML) with T and the beta schedule documented.
- ``canonical``: palm-direction (yaw) canonicalisation of scenes and grasps (Fig. 4).
- ``pointcloud``, ``pointnet2``: object point clouds and the pure-torch PointNet++ encoder.
- ``representation``, ``keypoint_ik``: hand keypoints (or the joint 31-vector) and the IK
  back to a palm pose and joints.
- ``model``, ``ddpm``: the cross-attention denoiser and the DDPM.
- ``data``, ``train``, ``checkpoint``: training examples from Grasp'Em, the resumable
  training loop and its safetensors checkpoints (``apps/train_diffusion.py``).
- ``sampler``, ``contacts``: ``sample(scene, n, palm_direction=None, seed=0)`` -> PreGrasps.
- ``splits``, ``evaluate``: Gen-Pl / Gen-Com / Gen-Geo and the pre-grasp evaluation.
- ``toy_data``: proxy data (not grasps) for tests and smoke runs.
"""
