"""Benchmarks: reproduce the paper's experiments and measure speed."""
