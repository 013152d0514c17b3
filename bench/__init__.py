"""Benchmarks of the balloon solver: `python -m bench speed|accuracy|scaling|all|chart` (see README.md)."""
