"""bench.common: the command a result file records names the module that ran and quotes its arguments, so
it can be run again as written."""
from bench.common import entry_module


def test_entry_module_names_the_benchmark_that_ran():
    assert entry_module("/repo/bench/ab.py") == "bench.ab"          # python -m bench.ab
    assert entry_module("/repo/bench/__main__.py") == "bench"       # python -m bench
    assert entry_module("/usr/bin/pytest") == "bench"               # imported by a test
    assert entry_module("/repo/tools/ab.py") == "bench"             # not a bench module


def test_recorded_command_keeps_empty_and_spaced_arguments(monkeypatch):
    import shlex
    import sys

    import bench.common as common

    argv = ["/repo/bench/cpu_threads.py", "--shared", "", "--out", "/tmp/a b"]
    monkeypatch.setattr(sys, "argv", argv)
    monkeypatch.setattr(common, "_META", None)
    words = shlex.split(common.metadata("cpu", False)["command"])
    assert words[1:] == ["-m", "bench.cpu_threads"] + argv[1:]
