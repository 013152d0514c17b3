"""bench.ab's summary: each version's mean frame, its ratio to the tree's, and the median over
rounds of the ratio within a round, which one slow round (this shared host swings 0.6-3x within
a minute, session 26) does not move."""
import math

from bench.ab import summarise


def test_median_of_round_ratios_ignores_one_slow_round_that_the_mean_does_not():
    rows = []
    for k, (tree, old) in enumerate([(10.0, 11.0), (10.0, 11.0), (10.0, 40.0), (20.0, 22.0)]):  # round 2: old slowed
        rows += [{"tag": "tree", "mesh": "m", "method": "jacobi", "round": k, "ms": tree},
                 {"tag": "abc1234", "mesh": "m", "method": "jacobi", "round": k, "ms": old}]
    rows.append({"tag": "tree", "mesh": "m", "method": "gauss_seidel", "round": 0, "ms": 5.0})  # a version that skipped it
    (gs, jac) = summarise(rows, ["tree", "abc1234"])
    assert (jac["mesh"], jac["method"]) == ("m", "jacobi")
    assert math.isclose(jac["mean_ms"]["tree"], 12.5) and math.isclose(jac["mean_ms"]["abc1234"], 21.0)
    assert math.isclose(jac["ratio_of_means"]["abc1234"], 21.0 / 12.5)  # 1.68: the slow round dominates
    assert math.isclose(jac["median_round_ratio"]["abc1234"], 1.1)  # 1.1, 1.1, 4.0, 1.1
    assert gs["mean_ms"] == {"tree": 5.0} and gs["ratio_of_means"] == {} and gs["median_round_ratio"] == {}
