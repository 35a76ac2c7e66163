"""dcbf eval: JSON keys, metric arithmetic on a tiny run, identical trials for every pair, the table, bad input."""

import json

import numpy as np
import pytest

from dcbf.cli import main
from dcbf.evaluation.closed_loop import EvalResult, evaluate, markdown_table, pick_intervention_trial, read_json, write_json

SCENE = "lobby"  # the built-in scene of the conftest fixtures

KEYS = {"scene", "nominal", "filter", "trials", "seed", "SR", "CFR", "margin_m", "T_s", "S", "D", "TO", "ci95", "per_trial"}


@pytest.fixture(scope="module")
def tiny_run():
    return evaluate(SCENE, ["expert", "forward"], ["none", "teacher"], trials=3, seed=5, num_workers=1, quiet=True)


def test_eval_json_keys_and_metric_arithmetic(tiny_run, tmp_path):
    path = write_json(tiny_run, tmp_path / "r.json")
    loaded = json.loads(path.read_text())
    again = read_json(path)  # the inverse of write_json, for tables that reuse cells
    assert [(r.scene, r.nominal, r.filter, r.trials, r.seed, r.metrics, r.per_trial, r.trial_set) for r in again] == [
        (r.scene, r.nominal, r.filter, r.trials, r.seed, r.metrics, r.per_trial, r.trial_set) for r in tiny_run]
    assert [(r["nominal"], r["filter"]) for r in loaded] == [("expert", "none"), ("expert", "teacher"), ("forward", "none"), ("forward", "teacher")]
    for r in loaded:
        assert KEYS <= set(r)
        assert (r["scene"], r["trials"], r["seed"], len(r["per_trial"])) == (SCENE, 3, 5, 3)
        outcomes = [t["outcome"] for t in r["per_trial"]]
        success = [o == "success" for o in outcomes]
        assert r["SR"] == pytest.approx(np.mean(success))
        assert r["CFR"] == pytest.approx(np.mean([o not in ("S", "D") for o in outcomes]))
        for key in ("S", "D", "TO"):
            assert r[key] == pytest.approx(np.mean([o == key for o in outcomes]))
        assert r["SR"] + r["S"] + r["D"] + r["TO"] == pytest.approx(1.0)
        # Failed trials count as 0 m of margin and 50 s of time.
        assert r["margin_m"] == pytest.approx(np.mean([t["min_distance_m"] if s else 0.0 for t, s in zip(r["per_trial"], success)]))
        assert r["T_s"] == pytest.approx(np.mean([t["time_s"] if s else 50.0 for t, s in zip(r["per_trial"], success)]))
        for key in ("SR", "CFR", "S", "D", "TO"):
            assert 0.0 <= r[key] <= 1.0
        if r["filter"] == "none":
            assert all(t["interventions"] == 0 for t in r["per_trial"])


def test_eval_same_seed_same_trials_for_every_policy_and_filter(tiny_run):
    def trial_keys(result):
        return [(t["index"], tuple(t["start"]), tuple(t["goal"]), t["behaviour"]) for t in result.per_trial]

    reference = trial_keys(tiny_run[0])
    assert [k[0] for k in reference] == [0, 1, 2]
    for result in tiny_run[1:]:
        assert trial_keys(result) == reference
    again = evaluate(SCENE, ["forward"], ["none"], trials=3, seed=5, num_workers=1, quiet=True)[0]
    assert again.per_trial == tiny_run[2].per_trial  # a rerun reproduces every number
    other_seed = evaluate(SCENE, ["forward"], ["none"], trials=1, seed=6, num_workers=1, quiet=True)[0]
    assert other_seed.per_trial[0]["start"] != tiny_run[2].per_trial[0]["start"]


def test_eval_validation_trials_are_the_validation_namespace_never_the_reported_ones(tiny_run):
    from teacher_drake.seeds import validation_trial_seed
    from teacher_drake.world.scenarios import sample_trials

    validation = evaluate(SCENE, ["forward"], ["none"], trials=2, seed=5, num_workers=1, quiet=True, trial_set="validation")[0]
    expected = sample_trials(SCENE, validation_trial_seed(5), 2)
    assert [tuple(t["start"]) for t in validation.per_trial] == [tuple(float(v) for v in t.start) for t in expected]
    assert validation.per_trial[0]["start"] != tiny_run[2].per_trial[0]["start"]
    assert (validation.trial_set, tiny_run[0].trial_set) == ("validation", "eval")
    assert validation.to_json()["trial_set"] == "validation"
    with pytest.raises(ValueError, match="trial_set"):
        evaluate(SCENE, ["forward"], ["none"], trials=1, seed=5, num_workers=1, quiet=True, trial_set="train")


def test_eval_markdown_table_shows_percent_like_the_paper():
    metrics = {"SR": 0.5, "CFR": 0.75, "margin_m": 0.123, "T_s": 31.25, "S": 0.125, "D": 0.125, "TO": 0.25}
    table = markdown_table([EvalResult("lobby", "expert", "teacher", 8, 0, metrics, [])])
    header, rule, row = table.splitlines()
    assert header.startswith("| Scene | Nominal | Filter | Trials | SR (%) | CFR (%) | m (m) | T (s)")
    assert rule.count("|") == header.count("|")
    assert row == "| lobby | expert | teacher | 8 | 50.0 [21.5, 78.5] | 75.0 [40.9, 92.9] | 0.12 | 31.2 | 12.5 [2.2, 47.1] | 12.5 [2.2, 47.1] | 25.0 [7.1, 59.1] |"


def test_eval_pick_intervention_trial_prefers_an_avoided_human_collision():
    def result(filter_name, rows):
        trials = [{"index": i, "outcome": o, "interventions": n} for i, (o, n) in enumerate(rows)]
        return EvalResult("s", "expert", filter_name, len(rows), 0, {}, trials)

    none = result("none", [("success", 0), ("D", 0), ("TO", 0), ("D", 0)])
    teacher = result("teacher", [("success", 40), ("success", 5), ("success", 30), ("D", 50)])
    assert pick_intervention_trial(none, teacher) == 1
    quiet = result("teacher", [("success", 0)] * 4)
    assert pick_intervention_trial(none, quiet) is None


def test_eval_rejects_bad_input():
    with pytest.raises(ValueError, match="unknown safety filter 'pupil'"):
        evaluate(SCENE, ["expert"], ["pupil"], trials=1, num_workers=1)
    with pytest.raises(ValueError, match="trials must be >= 1"):
        evaluate(SCENE, ["expert"], ["none"], trials=0, num_workers=1)
    with pytest.raises(ValueError, match="unknown nominal policy"):
        evaluate(SCENE, ["walker"], ["none"], trials=1, num_workers=1, quiet=True)


def test_eval_cli_writes_json_and_prints_the_table(tmp_path, capsys):
    out = tmp_path / "eval.json"
    code = main(["eval", "--scene", SCENE, "--nominal", "forward", "--filter", "none,teacher", "--trials", "1", "--seed", "2", "--workers", "1", "--quiet", "--json", str(out)])
    assert code == 0
    printed = capsys.readouterr().out
    assert "| lobby | forward | none | 1 |" in printed and "| lobby | forward | teacher | 1 |" in printed
    assert [r["filter"] for r in json.loads(out.read_text())] == ["none", "teacher"]
    assert main(["eval", "--scene", "nowhere", "--nominal", "forward", "--trials", "1", "--workers", "1", "--quiet"]) == 2
    assert "dcbf eval: error:" in capsys.readouterr().err
