"""Batched closed-loop evaluation, reports and ablation grids (the evaluation issue).

Built so far: ``policy.CheckpointPolicy``, which serves a training run or parameter checkpoint
directory as a batch -> action-chunk callable with the training loader's preprocessing. The
rollout loop, ``cogvla eval``, the reports and ``cogvla grid`` are not built yet.
"""
