"""bench.common: the command a result file records names the module that ran, so it can be run again."""
from bench.common import entry_module


def test_entry_module_names_the_benchmark_that_ran():
    assert entry_module("/repo/bench/ab.py") == "bench.ab"          # python -m bench.ab
    assert entry_module("/repo/bench/__main__.py") == "bench"       # python -m bench
    assert entry_module("/usr/bin/pytest") == "bench"               # imported by a test
    assert entry_module("/repo/tools/ab.py") == "bench"             # not a bench module
