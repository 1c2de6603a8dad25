"""Benchmarks: each prints a table and writes JSON under bench/results/.

Not built yet (the performance issue).
"""
