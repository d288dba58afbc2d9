"""Benchmarks: speed and accuracy measurements that print JSON; never part of the test run."""
