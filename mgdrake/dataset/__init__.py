"""The Grasp'Em dataset: synthesised pre-grasps stored as resumable, checksummed shards.

A layer above ``mgdrake.grasp`` (which never imports it) and below the learners that read
it (``mgdrake.diffusion``):

- ``store``: ``GraspBatch``, shards, the manifest, reading and verifying a directory.
- ``stats``, ``torch_dataset``: the statistics plot and the torch ``GraspDataset`` (kept
  apart: matplotlib and torch are slow to import, and the writers need only numpy).
- ``synthesis_tasks``: DFC synthesis as independent ``(combination, seed, batch)`` tasks,
  one shard each (``apps/synthesize.py``).
- ``program_tasks``: the pre-grasp program over a dataset, into a dataset of its own.
- ``sources``: ``LoadPreGraspsFrom``, pre-grasps from a YAML file, a directory of them or a
  dataset directory.
- ``cli``: ``python -m mgdrake.dataset {stats,verify} DIR``.
"""
