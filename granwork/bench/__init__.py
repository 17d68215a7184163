"""Benchmarks: time per material and against N (``speed``), run time against error over the
numerical settings (``accuracy``)."""
