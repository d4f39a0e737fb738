"""Test and benchmark support (Monte Carlo diagnosis scenarios, recursive-estimator throughput):
used by tests/ and benchmarks/, not part of the public API.
"""
