"""dcbf distill without simulation: the budget plan, the round choice, config checks and the CLI's errors."""

import json
import math
from dataclasses import replace

import pytest

from dcbf.evaluation.distill import SIZE_FIELDS, DistillConfig, Rates, better, estimate, plan

BASE = DistillConfig(scene="lobby", nominals=("expert", "forward"), rounds=1, validation_trials=5, trials=10)
RATES = Rates(episode_s=10.0, steps_per_episode=100.0, augment_s_per_state=0.001, train_s_per_state=0.004)


def test_estimate_by_hand():
    # 2 nominals: 4 initial sources x 20 episodes + 1 round x 2 x 10 = 100 episodes of 10 s / 2 workers + 100 states x 1 ms
    est = estimate(BASE, RATES, workers=2)
    assert est["data"] == pytest.approx(100 * (5.0 + 0.1))
    states0 = 0.85 * 80 * 100
    assert est["train"] == pytest.approx((10 * states0 + 4 * (states0 + 0.85 * 20 * 100)) * 0.004)
    assert est["validate"] == pytest.approx(2 * 2 * 5 * 5.0)  # round 0's student and round 1's
    assert est["evaluate"] == pytest.approx(3 * 2 * 10 * 5.0)


@pytest.mark.parametrize("minutes", [20, 60, 240])
def test_plan_fills_the_budget_without_exceeding_it(minutes):
    p = plan(BASE, (), RATES, 60.0 * minutes, workers=2)
    c = p.config
    assert sum(p.estimate_s.values()) <= 60.0 * minutes
    bigger = replace(c, epochs=c.epochs + 1, round_epochs=math.ceil((c.epochs + 1) / 2))
    assert sum(estimate(bigger, RATES, 2).values()) > 60.0 * minutes  # the largest epoch count that fits
    assert c.round_episodes == math.ceil(c.episodes / 2) and c.round_epochs == math.ceil(c.epochs / 2)
    assert "plan:" in p.text() and "of a" not in p.text()  # the budget is shown only when the config carries it


def test_more_budget_gives_more_episodes_and_no_fewer_epochs():
    small, large = (plan(BASE, (), RATES, 60.0 * m, workers=2).config for m in (20, 240))
    assert large.episodes > small.episodes and large.epochs >= small.epochs


def test_explicit_sizes_win_over_the_budget():
    p = plan(BASE, ("episodes", "round_epochs"), RATES, 3600.0, workers=2)
    assert p.config.episodes == BASE.episodes and p.config.round_epochs == BASE.round_epochs
    assert p.config.epochs != BASE.epochs  # the free ones are planned
    assert plan(BASE, SIZE_FIELDS, RATES, 3600.0, workers=2).config == BASE


def test_a_budget_too_small_for_the_smallest_run_is_refused():
    with pytest.raises(ValueError, match=r"smallest run needs .* minutes"):
        plan(BASE, (), RATES, 60.0, workers=1)


def test_without_a_budget_the_config_is_kept():
    assert plan(BASE, (), None, None, workers=1).config == BASE
    assert plan(BASE, (), RATES, None, workers=1).estimate_s == estimate(BASE, RATES, 1)


def test_round_choice_by_sr_plus_cfr():
    assert better({"SR": 0.5, "CFR": 0.9}, {"SR": 0.4, "CFR": 0.9})
    assert not better({"SR": 0.6, "CFR": 0.5}, {"SR": 0.4, "CFR": 0.9})
    assert better({"SR": 0.4, "CFR": 0.9}, {"SR": 0.4, "CFR": 0.9})  # a tie keeps the round's student


@pytest.mark.parametrize(
    ("change", "match"),
    [({"rounds": -1}, "rounds"), ({"episodes": 0}, "episodes"), ({"nominals": ("forward",), "round_episodes": 1}, "round-episodes"),
     ({"nominals": ("expert", "expert")}, "once each"), ({"seed": 10**6}, "seed"), ({"round_lr": 0.0}, "round-lr"), ({"head": "cnn"}, "head")],
)
def test_bad_configs_are_refused(change, match):
    with pytest.raises(ValueError, match=match):
        replace(BASE, **change)


def test_the_head_reaches_every_training_of_the_run(tmp_path, monkeypatch):
    import student_edge.train as train_module
    from dcbf.evaluation import distill

    seen = []
    monkeypatch.setattr(train_module, "train", lambda datasets, folder, config, **kw: seen.append(config) or (_ for _ in ()).throw(RuntimeError("stop")))
    run = distill._Run(replace(BASE, head="safe-set"), tmp_path, 1, None, True, None, None)
    for kwargs in ({"epochs": 2}, {"epochs": 1, "init": "x.pt"}):  # round 0 and a round's fine-tuning
        with pytest.raises(RuntimeError, match="stop"):
            run.train([tmp_path / "data"], tmp_path / "student", **kwargs)
    assert [c.model["head"] for c in seen] == ["safe-set", "safe-set"]


def test_cli_reports_bad_input_without_a_traceback(tmp_path, capsys):
    from dcbf.cli import main

    assert main(["distill", "no-such-scene", "--out", str(tmp_path / "x"), "--quiet"]) == 2
    assert "dcbf distill: error:" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
    assert main(["distill", "lobby", "--out", str(tmp_path / "y"), "--nominal", "forward", "--round-episodes", "1", "--quiet"]) == 2
    assert "round-episodes" in capsys.readouterr().err


def test_a_stage_is_reused_only_for_the_record_that_made_it(tmp_path):
    from dcbf.evaluation.distill import Stage

    record = {"stage": "collect", "version": 1, "config": {"episodes": 2}, "after": []}
    stage = Stage("collect", tmp_path / "collect", record)
    assert stage.done() is None
    stage.start()
    (stage.folder / "partial").write_text("episode 1")
    stage.start()  # a started stage of the same record is resumed, not cleared
    assert (stage.folder / "partial").is_file()
    stage.finish({"episodes": 2}, 1.5)
    assert stage.done()["result"] == {"episodes": 2}
    for other in ({**record, "version": 2}, {**record, "after": ["abc"]}):
        newer = Stage("collect", tmp_path / "collect", other)
        assert newer.done() is None
        newer.start()  # made by another version or input: cleared and redone
        assert not (newer.folder / "partial").exists() and newer.done() is None
        stage.start()
        (stage.folder / "partial").write_text("episode 1")
        stage.finish({"episodes": 2}, 1.5)


def test_bumping_a_stage_version_redoes_that_stage_and_every_later_one(tmp_path, monkeypatch):
    """Each stage's record names the key of the stage before it, so a new version of one stage changes the records of
    all that follow: a rerun redoes it and everything after it, and reuses everything before it."""
    from dcbf.evaluation import distill

    names = ["collect", "augment", "train", "export", "evaluate"]

    def rerun() -> list[str]:
        made = []
        run = distill._Run(BASE, tmp_path, 1, None, True, None, None)
        for name in names:
            run.stage(name, name, {"episodes": 2}, lambda folder, name=name: made.append(name) or {"made": name})
        return made

    assert rerun() == names and rerun() == []
    monkeypatch.setitem(distill.STAGE_VERSIONS, "augment", distill.STAGE_VERSIONS["augment"] + 1)
    assert rerun() == ["augment", "train", "export", "evaluate"] and rerun() == []
    monkeypatch.setitem(distill.STAGE_VERSIONS, "export", distill.STAGE_VERSIONS["export"] + 1)
    assert rerun() == ["export", "evaluate"]


def test_each_round_collects_on_its_own_collection_seed(tmp_path, monkeypatch):
    """Collection seed K (here 3) for the initial data, K + r for round r's student rollouts: trial seeds 1e6 + 3, 1e6 + 4,
    1e6 + 5, so no round drives the trials of the initial collection or of the round before it. (The collection itself
    is stopped once its config is made; ``test_distill_run`` checks the seeds in a real run's datasets.)"""
    import teacher_drake.dataset.collect as collect_module
    from dcbf.evaluation import distill
    from teacher_drake.seeds import collect_trial_seed

    seen = []

    def stop(config, folder, **kwargs):
        seen.append(config)
        raise RuntimeError("stop")

    monkeypatch.setattr(collect_module, "collect", stop)
    run = distill._Run(replace(BASE, seed=3, rounds=2), tmp_path, 1, None, True, None, None)
    with pytest.raises(RuntimeError, match="stop"):
        run.collect(tmp_path / "collect" / "data", episodes=BASE.episodes)  # as main's collect stage calls it
    current = {"from": "train", "checkpoint": "train/student/student.pt", "onnx": "train/filter.onnx"}
    for r in (1, 2):
        with pytest.raises(RuntimeError, match="stop"):
            distill._round(run, tmp_path / f"round{r}", r, current, [tmp_path / "collect" / "data"])
    assert [c.seed for c in seen] == [3, 4, 5] and [c.rollouts for c in seen][1:] == [("student",), ("student",)]
    assert [collect_trial_seed(c.seed) for c in seen] == [1_000_003, 1_000_004, 1_000_005]


@pytest.mark.parametrize("scene", ["outside", "library", "lobby"])
def test_each_shipped_student_names_the_distill_command_of_its_recipe(scene):
    import json
    import shlex

    from dcbf.cli import build_parser
    from dcbf.commands.distill import config_from_args
    from student_edge.checkpoint import PRETRAINED_DIR

    record = json.loads((PRETRAINED_DIR / f"{scene}.json").read_text())
    argv = shlex.split(record["distill_command"])
    assert argv[:3] == ["dcbf", "distill", scene]
    config, given = config_from_args(build_parser().parse_args(argv[1:]))
    train = record["train_config"]
    kept = 1 if train.get("init") else 0  # a round's student is round 0's fine-tuned; the run's validation may keep either
    assert config.rounds >= kept and config.seed == train["seed"] and config.per_state == 8
    assert (config.round_epochs, config.round_lr) == (train["epochs"], train["lr"]) if kept else (config.epochs, config.lr) == (train["epochs"], train["lr"])
    assert sorted(given) == sorted(["episodes", "epochs"] + (["round_episodes", "round_epochs"] if config.rounds else []))
    assert config.head == record["model_config"].get("head", "mlp") == train["model"].get("head", "mlp")
    assert config.grid_stride == record["model_config"].get("grid_stride", 8) and config.rest_hold == record["model_config"].get("rest_hold", 0.0)


LOBBY_P4 = DistillConfig(scene="lobby", nominals=("expert", "il", "rl", "forward"), episodes=250, epochs=12, rounds=1, round_episodes=60, round_epochs=3,
                         validation_trials=60, trials=20, threads=2)
"""`dcbf distill lobby --out runs/distill/lobby-p4 --episodes 250 --epochs 12 --rounds 1 --round-episodes 60 --round-epochs 3
--validation-trials 60 --trials 20 --workers 2 --threads 2`, started before the stopping rule existed."""
LOBBY_P4_RECORDS = {
    "collect": {"stage": "collect", "version": 2, "config": {"scene": "lobby", "nominals": ["expert", "il", "rl", "forward"], "episodes": 250, "seed": 0, "time_limit_s": 50.0}, "after": []},
    "augment": {"stage": "augment", "version": 1, "config": {"per_state": 8, "seed": 0}, "after": ["0aee226f4e6324cf"]},
}
"""The collect and augment records that run's code (d902fea) writes (collect's is lobby-p4's collect/stage.json)."""


def test_a_run_started_before_the_new_fields_resumes_reusing_its_collect_and_augment(tmp_path, monkeypatch):
    """Its distill.json lacks ``patience``: it compares as the default, the finished collect and augment stages are reused
    (the hook sees neither start), and the run goes on to train; another patience is refused as another config."""
    from dcbf.evaluation import distill

    old = {k: v for k, v in LOBBY_P4.to_json().items() if k != "patience"}
    given = ["episodes", "epochs", "round_episodes", "round_epochs"]
    (tmp_path / "distill.json").write_text(json.dumps({"request": {"config": old, "given": given}, "config": old, "plan": {"estimate_s": {}, "rates": None}}))
    for name, record in LOBBY_P4_RECORDS.items():
        (tmp_path / name).mkdir()
        (tmp_path / name / "stage.json").write_text(json.dumps(record))
        (tmp_path / name / "done.json").write_text(json.dumps({"record": record, "result": {}, "wall_s": 1.0}))

    class Reached(Exception):
        pass

    def hook(stage: str, phase: str) -> None:
        raise Reached(stage)

    with pytest.raises(Reached, match="^train$"):
        distill.main(LOBBY_P4, tmp_path, given=given, workers=2, quiet=True, hook=hook)
    with pytest.raises(distill.ConfigMismatch, match="patience: 2 in DIR, 3 now"):
        distill.main(replace(LOBBY_P4, patience=3), tmp_path, given=given, workers=2, quiet=True, hook=hook)


def test_the_model_fields_reach_every_training_and_enter_the_train_record_only_when_changed(tmp_path, monkeypatch):
    """``--grid-stride`` and ``--rest-hold`` become the ``TrainConfig.model`` of the round-0 student (and so of every round,
    which starts from it) and join the train stage's record; at their defaults the record is the one written before
    they existed, so a finished run keeps its train stage."""
    import student_edge.train
    from dcbf.evaluation import distill

    seen = []

    class Reached(Exception):
        pass

    def train(datasets, folder, config, resume=False, quiet=False):
        seen.append(config)
        raise Reached

    monkeypatch.setattr(student_edge.train, "train", train)
    given = ["episodes", "epochs", "round_episodes", "round_epochs"]
    records = {}
    for name, config in (("default", LOBBY_P4), ("finer", replace(LOBBY_P4, grid_stride=4, rest_hold=0.1))):
        out = tmp_path / name
        for stage, record in LOBBY_P4_RECORDS.items():
            (out / stage).mkdir(parents=True)
            (out / stage / "stage.json").write_text(json.dumps(record))
            (out / stage / "done.json").write_text(json.dumps({"record": record, "result": {}, "wall_s": 1.0}))
        with pytest.raises(Reached):
            distill.main(config, out, given=given, workers=1, quiet=True)
        records[name] = json.loads((out / "train" / "stage.json").read_text())["config"]
    assert seen[0].model == {"head": "mlp"} and seen[1].model == {"head": "mlp", "grid_stride": 4, "rest_hold": 0.1}
    assert sorted(records["default"]) == ["epochs", "head", "lr", "patience", "rounds", "seed", "threads", "validation_trials"]
    assert records["finer"] == {**records["default"], "grid_stride": 4, "rest_hold": 0.1}
    with pytest.raises(ValueError, match="grid_stride must be one of"):  # before anything is written
        distill.main(replace(LOBBY_P4, grid_stride=6), tmp_path / "bad", given=given, workers=1, quiet=True)
    assert not (tmp_path / "bad").exists()
