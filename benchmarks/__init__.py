"""Benchmarks that measure and print (never assert): ``python -m benchmarks [NAME ...]``."""
