"""bench.stability's --set: a config override for every run of the suite (e.g. comparing the
stability verdicts of solver.volume_every=2 against the default), checked before any run and
tagged in the results' names so the default suite's files are not overwritten."""
import pytest

from bench import stability
from solver.config import ConfigError


def test_overrides_parse_as_yaml_values_and_reject_bad_ones():
    assert stability.parse_overrides(["solver.volume_every=2", "solver.relaxation=1.2"]) == [
        ("solver", "volume_every", 2), ("solver", "relaxation", 1.2)]
    with pytest.raises(ConfigError, match="unknown parameter"):
        stability.parse_overrides(["solver.volume_evry=2"])
    with pytest.raises(ConfigError, match="volume_every"):
        stability.parse_overrides(["solver.volume_every=-1"])
    with pytest.raises(SystemExit, match="SECTION.KEY=VALUE"):
        stability.parse_overrides(["volume_every=2"])


def test_every_case_takes_the_override_and_the_tag_names_it():
    cases = stability.build_cases("cpu", quick=True)
    meta = {"device_tag": "cpu"}
    stability.apply_overrides(cases, meta, stability.parse_overrides(["solver.iterations=7"]))
    assert meta["device_tag"] == "cpu_iterations7" and meta["overrides"] == {"solver.iterations": 7}
    assert all(c["cfg"]["solver"]["iterations"] == 7 and c["iterations"] == 7 for c in cases)
    # (the variants' own settings stay: the override adds to them)
    assert {c["method"] for c in cases} >= {"jacobi", "gauss_seidel"}


def test_compare_ranks_statuses_run_by_run(tmp_path):
    from bench import stability_compare as sc

    def rows(*statuses):
        return {("XPBD-GS s4 gon", "release", str(i)): {"status": s, "reason": ""} for i, s in enumerate(statuses)}

    c = sc.compare(rows("stable", "saved", "failed", "degraded"), rows("stable", "failed", "degraded", "degraded"))
    assert c["same"] == 2
    assert [(e[0][2], e[1], e[2]) for e in c["worse"]] == [("1", "saved", "failed")]
    assert [(e[0][2], e[1], e[2]) for e in c["better"]] == [("2", "failed", "degraded")]
    # a gzipped suite file reads as a plain one does
    import gzip
    import json

    path = tmp_path / "s.json.gz"
    with gzip.open(path, "wt") as fh:
        json.dump({"meta": {"commit": "x"}, "rows": [{"variant": "v", "axis": "a", "x": 1, "status": "stable"}]}, fh)
    got, meta = sc.load(str(path))
    assert meta["commit"] == "x" and got[("v", "a", "1")]["status"] == "stable"


def test_compare_names_a_missing_corrupt_or_foreign_file(tmp_path):
    from bench import stability_compare as sc

    with pytest.raises(SystemExit, match="cannot read .*nope.json"):
        sc.load(str(tmp_path / "nope.json"))
    (tmp_path / "cut.json").write_text('{"meta": {}, "rows": [')
    with pytest.raises(SystemExit, match="is not JSON"):
        sc.load(str(tmp_path / "cut.json"))
    (tmp_path / "plain.json.gz").write_text("{}")  # named .gz, not gzip
    with pytest.raises(SystemExit, match="cannot read"):
        sc.load(str(tmp_path / "plain.json.gz"))
    (tmp_path / "other.json").write_text('{"rows": [{"variant": "v"}]}')
    with pytest.raises(SystemExit, match="not a stability suite's results"):
        sc.load(str(tmp_path / "other.json"))
