"""Benchmark modules: one per area, each registering functions with
``app.benchmarks.framework.benchmark``."""
