"""Batched closed-loop evaluation, reports and ablation grids.

Not built yet (the evaluation issue).
"""
