"""``softarm tune``: a real Optuna study of real training runs, on a 5-element arm."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
import yaml

from agents.cli import main
from agents.experiments.tuning import (
    OptunaMissingError,
    baseline_params,
    hyperparams_of,
    score_of,
    tune,
)
from agents.rl.hyperparams import load_hyperparams

ROOT = Path(__file__).resolve().parents[2]
ENV_KWARGS = {"n_elements": 5, "max_episode_steps": 10}
TINY_FILE = {
    "default": {
        "n_steps": 64,  # outside the search space: every trial keeps it
        "batch_size": 32,  # outside too
        "n_epochs": 5,
        "learning_rate": 3.0e-4,
        "gamma": 0.99,
        "vf_coef": 0.4,  # not searched at all
        "policy_kwargs": {"net_arch": {"pi": [64, 64], "vf": [64, 64]}, "log_std_init": -1.0},
    }
}


@pytest.fixture
def tiny_hyperparams(tmp_path: Path) -> Path:
    path = tmp_path / "tiny_ppo.yml"
    path.write_text(yaml.safe_dump(TINY_FILE), encoding="utf-8")
    return path


def test_search_space_params_become_hyperparameters_and_back() -> None:
    ppo = {"learning_rate": 1e-4, "policy_kwargs.net_arch": "64-64"}
    assert hyperparams_of("ppo", ppo) == {
        "learning_rate": 1e-4,
        "policy_kwargs": {"net_arch": {"pi": [64, 64], "vf": [64, 64]}},
    }
    assert hyperparams_of("sac", {"policy_kwargs.net_arch": "400-300"}) == {
        "policy_kwargs": {"net_arch": [400, 300]}
    }
    first_guess = ROOT / "results" / "tuning" / "sac_C" / "searched.yml"
    shipped = load_hyperparams("S", first_guess, algo="sac")
    params = baseline_params("sac", shipped, "S")
    assert params["learning_rate"] == 3.0e-4 and params["policy_kwargs.net_arch"] == "256-256"
    assert params["gradient_steps"] == 1 and params["learning_starts"] == 1000
    # a PPO network with different policy and value sizes has no label: left to the file
    uneven = {"policy_kwargs": {"net_arch": {"pi": [64, 64], "vf": [256, 256]}}}
    assert "policy_kwargs.net_arch" not in baseline_params("ppo", uneven, "C")
    # a value outside its range is left to the file, not forced into the space
    assert "n_steps" not in baseline_params("ppo", {"n_steps": 1024}, "C")
    assert score_of([{"final_error_m": e} for e in (9.0, 0.3, 0.2, 0.1)], 3) == pytest.approx(0.2)


def test_a_study_scores_real_runs_writes_best_yml_and_resumes(
    tmp_path: Path, tiny_hyperparams: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "study"
    args = ["tune", "--algo", "ppo", "--target", "C", "--timesteps", "64", "--out", str(out)]
    args += ["--n-envs", "1", "--n-elements", "5", "--max-steps", "10", "--eval-freq", "32"]
    args += ["--hyperparams", str(tiny_hyperparams)]
    assert main([*args, "--trials", "2"]) == 0
    assert "best trial" in capsys.readouterr().out
    report = json.loads((out / "tuning.json").read_text())
    trials = report["trials"]
    assert [t["state"] for t in trials] == ["complete", "complete"]

    # trial 0 is the file's own configuration: every key outside the space kept
    baseline = trials[0]
    assert baseline["baseline"] and "n_steps" not in baseline["params"]
    run0 = json.loads((out / "trials" / "trial_0" / "run.json").read_text())
    assert run0["config"]["hyperparams"] == load_hyperparams("C", tiny_hyperparams)
    # a searched trial trains with its sampled values over the file's others
    run1 = json.loads((out / "trials" / "trial_1" / "run.json").read_text())
    assert run1["config"]["hyperparams"]["n_steps"] == trials[1]["params"]["n_steps"]
    assert run1["config"]["hyperparams"]["vf_coef"] == 0.4
    for trial, run in zip(trials, (run0, run1), strict=True):
        assert trial["score_m"] == pytest.approx(score_of(run["learning_curve"], 3))
        trial_dir = out / "trials" / f"trial_{trial['number']}"
        assert not list(trial_dir.glob("checkpoints/*")) and (trial_dir / "model.zip").is_file()

    # best.yml is a hyperparameter file that training accepts, holding the best trial
    best = report["best_trial"]
    assert best["score_m"] == min(t["score_m"] for t in trials)
    runs = {0: run0, 1: run1}
    tuned = load_hyperparams("C", out / "best.yml")
    assert tuned == runs[best["number"]]["config"]["hyperparams"]
    table = (out / "tuning.md").read_text()
    assert "| 0 (shipped)" in table and "**best**" in table
    assert (out / "tuning.png").read_bytes()[:4] == b"\x89PNG"

    # a second call continues the same study: one more trial, the first two untouched,
    # and the continued sampler does not repeat a trial already run
    assert main([*args, "--trials", "3"]) == 0
    again = json.loads((out / "tuning.json").read_text())["trials"]
    assert len(again) == 3 and again[:2] == trials
    assert again[2]["params"] not in (trials[0]["params"], trials[1]["params"])
    # other settings are another study: refused, naming what differs
    same = {"n_envs": 1, "hyperparams_path": tiny_hyperparams, "eval_freq": 32}
    with pytest.raises(ValueError, match=r"another study \(differs in \['timesteps'\]"):
        tune("ppo", "C", out, 3, 128, env_kwargs=ENV_KWARGS, **same)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"differs in \['train_options'\]"):
        tune("ppo", "C", out, 3, 64, env_kwargs={"n_elements": 10}, **same)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="another algorithm or task needs another folder"):
        tune("sac", "C", out, 3, 64, env_kwargs=ENV_KWARGS, n_envs=1, eval_freq=32)
    sac_file = ROOT / "agents/rl/hyperparams/sac.yml"
    with pytest.raises(ValueError, match=r"differs in \['algo', 'hyperparams_sha256'\]"):
        tune("sac", "C", out, 3, 64, n_envs=1, hyperparams_path=sac_file, eval_freq=32,
             env_kwargs=ENV_KWARGS)  # fmt: skip
    # the study keeps its own copy of the file: editing the original changes nothing
    # for it, and the edited file is refused as another baseline
    tiny_hyperparams.write_text(tiny_hyperparams.read_text().replace("0.4", "0.3"))
    kept = tune("ppo", "C", out, 3, 64, n_envs=1, env_kwargs=ENV_KWARGS, eval_freq=32)
    assert kept.trials == again
    with pytest.raises(ValueError, match=r"differs in \['hyperparams_sha256'\]"):
        tune("ppo", "C", out, 3, 64, env_kwargs=ENV_KWARGS, **same)  # type: ignore[arg-type]


def test_a_pruned_trial_stops_early_and_is_not_best(tmp_path: Path, tiny_hyperparams: Path) -> None:
    import optuna

    result = tune(
        "ppo",
        "C",
        tmp_path / "pruned",
        n_trials=1,
        timesteps=256,
        n_envs=1,
        hyperparams_path=tiny_hyperparams,
        pruner=optuna.pruners.ThresholdPruner(upper=0.0),  # any error prunes
        env_kwargs=ENV_KWARGS,
        eval_freq=32,
    )
    (trial,) = result.trials
    assert trial["state"] == "pruned" and trial["env_steps"] < 256
    assert result.best is None and not (tmp_path / "pruned" / "best.yml").exists()


def test_a_killed_trial_is_retried_with_its_parameters(
    tmp_path: Path, tiny_hyperparams: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A trial left running by a killed process (its heartbeat stopped) is failed and
    run again with the same parameters when the study is continued."""
    import time

    import optuna

    import agents.experiments.tuning as tuning

    monkeypatch.setattr(tuning, "HEARTBEAT_GRACE_S", 1)
    monkeypatch.setattr(tuning, "HEARTBEAT_INTERVAL_S", 1)
    out = tmp_path / "killed"
    options = {"n_envs": 1, "hyperparams_path": tiny_hyperparams, "eval_freq": 32}
    options["env_kwargs"] = ENV_KWARGS
    tune("ppo", "C", out, 1, 64, **options)  # type: ignore[arg-type]
    # what a killed process leaves: a trial marked running, whose heartbeat went quiet
    study = optuna.load_study(study_name="ppo-C", storage=f"sqlite:///{out / 'study.db'}")
    lr = optuna.distributions.FloatDistribution(5e-5, 1e-3, log=True)
    stale = study.ask({"learning_rate": lr})
    study._storage.record_heartbeat(stale._trial_id)  # type: ignore[attr-defined]
    time.sleep(2.5)
    result = tune("ppo", "C", out, 2, 64, **options)  # type: ignore[arg-type]
    states = [t["state"] for t in result.trials]
    assert states == ["complete", "fail", "complete"]
    assert result.trials[2]["params"]["learning_rate"] == stale.params["learning_rate"]


def test_an_orphan_of_a_dead_process_is_retried_at_once_and_a_live_one_refused(
    tmp_path: Path, tiny_hyperparams: Path
) -> None:
    """A lock left by a process that is gone: its running trial is retried without
    waiting for the heartbeat grace; a lock held by a live process refuses the call."""
    import socket
    import subprocess

    import optuna

    out = tmp_path / "orphan"
    options = {"n_envs": 1, "hyperparams_path": tiny_hyperparams, "eval_freq": 32}
    options["env_kwargs"] = ENV_KWARGS
    tune("ppo", "C", out, 1, 64, **options)  # type: ignore[arg-type]
    assert not (out / "tune.lock").exists()  # released when tune returns
    study = optuna.load_study(study_name="ppo-C", storage=f"sqlite:///{out / 'study.db'}")
    lr = optuna.distributions.FloatDistribution(5e-5, 1e-3, log=True)
    orphan = study.ask({"learning_rate": lr})  # its heartbeat is fresh: not yet stale
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)  # fmt: skip
    lock = {"pid": int(dead.stdout), "host": socket.gethostname()}
    with subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"]) as live:
        (out / "tune.lock").write_text(json.dumps({**lock, "pid": live.pid}))
        with pytest.raises(ValueError, match=rf"another softarm tune \(pid {live.pid}\)"):
            tune("ppo", "C", out, 2, 64, **options)  # type: ignore[arg-type]
        assert json.loads((out / "tune.lock").read_text())["pid"] == live.pid  # kept
        live.kill()
    (out / "tune.lock").write_text(json.dumps(lock))
    result = tune("ppo", "C", out, 2, 64, **options)  # type: ignore[arg-type]
    assert [t["state"] for t in result.trials] == ["complete", "fail", "complete"]
    assert result.trials[2]["params"]["learning_rate"] == orphan.params["learning_rate"]


def test_a_trial_stopped_by_ctrl_c_is_queued_again(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import functools

    import optuna

    import agents.rl.training as training

    @functools.wraps(training.train_rl)
    def interrupted(*args: object, **kwargs: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(training, "train_rl", interrupted)
    out = tmp_path / "ctrl_c"
    with pytest.raises(KeyboardInterrupt):
        tune("ppo", "C", out, 1, 64)
    study = optuna.load_study(study_name="ppo-C", storage=f"sqlite:///{out / 'study.db'}")
    failed, queued = study.trials
    assert (failed.state.name, queued.state.name) == ("FAIL", "WAITING")
    assert queued.user_attrs["baseline"] and queued.user_attrs["retry_of"] == 0
    assert not (out / "tune.lock").exists()


def test_bad_training_options_are_refused_before_a_study_is_recorded(tmp_path: Path) -> None:
    out = tmp_path / "typo"
    with pytest.raises(ValueError, match=r"unknown training options \['eval_fre'\]"):
        tune("ppo", "C", out, 1, 64, eval_fre=32)
    with pytest.raises(ValueError, match="eval_freq must be a positive integer"):
        tune("ppo", "C", out, 1, 64, eval_freq=0)
    with pytest.raises(ValueError, match="vector must be one of"):
        tune("ppo", "C", out, 1, 64, vector="bogus")
    # HER's baseline must start learning after one episode of every arm (17 x 300 here)
    with pytest.raises(ValueError, match="learning_starts 5000 must exceed"):
        tune("sac", "random", out, 1, 64, n_envs=17)
    assert not out.exists()  # nothing recorded: the corrected call starts afresh


def test_her_search_starts_learning_after_a_whole_episode_of_every_arm() -> None:
    from agents.experiments.tuning import search_space

    for n_envs, episode_steps in ((8, 300), (1, 10), (32, 300), (8, 1000)):
        starts = search_space("sac", "random", n_envs, episode_steps)["learning_starts"]
        assert min(starts.values) > n_envs * episode_steps  # type: ignore[union-attr]
    assert set(search_space("sac", "random")["learning_starts"].values) == {5000, 10000}  # type: ignore[union-attr]
    assert 1000 in search_space("sac", "C")["learning_starts"].values  # type: ignore[union-attr]


def test_tuning_without_optuna_names_the_extra(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "optuna", None)
    with pytest.raises(OptunaMissingError, match=r"soft-shape-envs\[tune\]"):
        tune("sac", "C", tmp_path, 1, 64)
    assert main(["tune", "--timesteps", "64", "--out", str(tmp_path / "cli")]) == 2


@pytest.mark.parametrize(("algo", "shipped_file"), [("ppo", "ppo_native8"), ("sac", "sac")])
def test_the_shipped_c_entries_are_the_published_best_trials(algo: str, shipped_file: str) -> None:
    """The tuned entry a user trains with is the best trial of the committed search."""
    from agents.rl.hyperparams import resolve_hyperparams

    published = ROOT / "results" / "tuning" / f"{algo}_C"
    best = load_hyperparams("C", published / "best.yml", algo=algo)
    assert load_hyperparams("C", resolve_hyperparams(shipped_file), algo=algo) == best
    # and best.yml is the searched file's entry with the best trial's values over it
    trial = json.loads((published / "tuning.json").read_text())["best_trial"]
    searched = published / "searched.yml"
    assert load_hyperparams("C", searched, trial["hyperparams"], algo) == best
