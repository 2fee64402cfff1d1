"""Result files: an agent from outside the repository enters the leaderboard through
``softarm evaluate --benchmark`` and ``softarm leaderboard --results``; a file of
another protocol or a malformed one is refused, naming what differs. Real physics on a
5-element arm, 10-step episodes; the outside agents are the ``plugin`` fixture's
(``conftest.py``)."""

from __future__ import annotations

import copy
import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from agents.cli import main
from agents.evaluation import ConstantAgent, evaluate, summarise
from agents.experiments.result_files import (
    RESULT_FORMAT_VERSION,
    SCHEMA_PATH,
    ResultFileError,
    agent_run,
    board_env_kwargs,
    check_protocol,
    read_result,
    result_document,
    task_protocol,
    validate_result,
    write_result,
)
from agents.experiments.statistics import AgentRun
from agents.registry import AGENT_FAMILIES, AGENTS, AgentSpec, get_agent_spec

SMALL = ["--n-elements", "5", "--max-steps", "10"]
ENV_KWARGS = {"n_elements": 5, "max_episode_steps": 10}


def _zero_run(task: str = "C", env_kwargs: dict | None = None) -> AgentRun:
    """The zero agent on ``task`` by the board's protocol, evaluated here."""
    import gymnasium as gym

    import soft_shape_envs  # noqa: F401

    env = gym.make("SoftArmShape-v0", **board_env_kwargs(task, env_kwargs or ENV_KWARGS))
    try:
        records = evaluate(ConstantAgent(np.zeros(10, np.float32)), env, [0])
    finally:
        env.close()
    return AgentRun("zero", task, "zero", records, training_samples=0, training_samples_kind="none")


def _zero_document(task: str = "C") -> dict:
    spec = get_agent_spec("zero")
    protocol = task_protocol(task, [0], ENV_KWARGS)
    return result_document(_zero_run(task), protocol, spec.family, spec.description)


def test_an_outside_agent_gets_its_row_from_its_result_files(plugin: Path) -> None:
    files = plugin / "submitted"
    bench = ["--plugin", "plugin_board_agents", "evaluate", "--benchmark", str(files), *SMALL]
    runs = str(plugin / "runs")
    assert main([*bench, "--agent", "plugin-policy", "--model", runs, "--tasks", "C"]) == 0
    assert main([*bench, "--agent", "plugin-hold", "--tasks", "C,tip"]) == 0
    written = sorted(p.relative_to(files).as_posix() for p in files.rglob("*.json"))
    assert written == [
        "plugin-hold/C/plugin-hold.json",
        "plugin-hold/tip/plugin-hold.json",
        "plugin-policy/C/seed_0.json",
        "plugin-policy/C/seed_1.json",
    ]
    seed_1 = read_result(files / "plugin-policy" / "C" / "seed_1.json")
    assert seed_1["agent"] == {
        "name": "plugin-policy",
        "family": "rl",
        "description": "a run folder with policy.json",
    }
    assert seed_1["run"]["seeds"] == [1] and seed_1["run"]["seed_kind"] == "training"
    assert seed_1["protocol"]["env_kwargs"]["n_elements"] == 5
    assert seed_1["protocol"]["env_kwargs"]["max_episode_steps"] == 10
    assert seed_1["protocol"]["evaluation_seeds"] == [0]
    assert [e["steps"] for e in seed_1["episodes"]] == [10]
    assert read_result(files / "plugin-hold" / "tip" / "plugin-hold.json")["protocol"]["task"][
        "tracked_points"
    ] == [5]

    out = plugin / "board"
    board = ["--plugin", "plugin_board_agents", "leaderboard", "--out", str(out), "--agent", "zero"]
    assert main([*board, "--tasks", "C,tip", *SMALL, "--results", str(files)]) == 0
    document = json.loads((out / "leaderboard.json").read_text())
    rows = {(r["task"], r["agent"]): r for r in document["rows"]}
    assert sorted(rows) == [
        ("C", "plugin-hold"),
        ("C", "plugin-policy"),
        ("C", "zero"),
        ("tip", "plugin-hold"),
        ("tip", "zero"),
    ]
    policy = rows["C", "plugin-policy"]
    assert policy["runs"] == 2 and policy["family"] == "rl"
    finals = [
        read_result(files / "plugin-policy" / "C" / f"seed_{s}.json")["summary"]["final_error_m"]
        for s in (0, 1)
    ]
    assert policy["final_error_m"] == pytest.approx(np.mean(finals), rel=1e-12)
    hold = read_result(files / "plugin-hold" / "C" / "plugin-hold.json")["summary"]["final_error_m"]
    assert rows["C", "plugin-hold"]["final_error_m"] == hold
    assert rows["C", "plugin-hold"]["family"] == "other"  # a plugin's default
    assert rows["C", "zero"]["family"] == "baseline"
    # like for like: the submitted seed 0 (the zero action) is the board's own zero row
    assert finals[0] == rows["C", "zero"]["final_error_m"]
    assert finals[1] != pytest.approx(finals[0], abs=1e-4)
    sources = {(r["agent"], r["run"]): r["result_file"] for r in document["runs"]}
    assert sources["plugin-policy", "seed_1"] == str(files / "plugin-policy" / "C" / "seed_1.json")
    assert sources["zero", "zero"] is None  # evaluated by the board
    assert document["config"]["results"] == [str(files)]
    assert "| C | plugin-policy |" in (out / "leaderboard.md").read_text()


def test_a_file_of_another_protocol_is_refused_naming_the_field(
    plugin: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    files = plugin / "submitted"
    command = [
        "--plugin",
        "plugin_board_agents",
        "evaluate",
        "--agent",
        "plugin-hold",
        "--tasks",
        "C",
    ]
    assert (
        main([*command, "--benchmark", str(files), "--n-elements", "10", "--max-steps", "10"]) == 0
    )
    path = files / "plugin-hold" / "C" / "plugin-hold.json"
    out = plugin / "board"
    board = ["--plugin", "plugin_board_agents", "leaderboard", "--out", str(out), "--agent", "zero"]
    assert main([*board, "--tasks", "C", *SMALL, "--results", str(files)]) == 2
    error = capsys.readouterr().err
    assert f"env_kwargs.n_elements: the board uses 5, {path} has 10" in error
    assert not out.exists()  # refused before the board evaluated anything


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (
            lambda d: d["protocol"].update(evaluation_seeds=[0, 1]),
            "evaluation_seeds: the board uses [0], x.json has [0, 1]",
        ),
        (
            lambda d: d["protocol"]["env_kwargs"].update(observation_noise_std=0.001),
            "env_kwargs.observation_noise_std: the board uses 0.0, x.json has 0.001",
        ),
        (
            lambda d: d["protocol"]["metrics"]["time_to_1cm_s"]["parameters"].update(
                threshold_m=0.02
            ),
            "metrics.time_to_1cm_s.parameters.threshold_m: the board uses 0.01, x.json has 0.02",
        ),
        (
            lambda d: d["episodes"][0]["desired_m"][0].__setitem__(0, 0.5),
            "episodes.targets_m[0][0][0]: the board uses",
        ),
        (
            lambda d: d["protocol"].update(env_id="SoftArmShape-v1"),
            'env_id: the board uses "SoftArmShape-v0", x.json has "SoftArmShape-v1"',
        ),
    ],
)
def test_every_protocol_field_is_compared(edit, message: str) -> None:
    document = _zero_document()
    expected = task_protocol("C", [0], ENV_KWARGS)
    check_protocol(document, expected, "x.json")  # the same protocol passes
    how_stepped = copy.deepcopy(document)
    how_stepped["protocol"]["env_kwargs"]["physics_backend"] = "pyelastica"
    check_protocol(how_stepped, expected, "x.json")  # not part of the protocol
    edit(document)
    with pytest.raises(ResultFileError, match="^" + re.escape(message)):
        check_protocol(document, expected, "x.json")


def test_the_schema_refuses_a_malformed_file_with_its_path(tmp_path: Path) -> None:
    document = _zero_document()
    del document["episodes"][0]["final_error_m"]
    with pytest.raises(
        ResultFileError, match=r"x.json: episodes\[0\]: 'final_error_m' is a required"
    ):
        validate_result(document, "x.json")

    document = _zero_document()
    document["protocol"]["env_kwargs"]["n_elements"] = "five"
    with pytest.raises(
        ResultFileError, match="protocol.env_kwargs.n_elements: 'five' is not of type"
    ):
        write_result(tmp_path / "bad.json", document)
    assert not (tmp_path / "bad.json").exists()  # never written

    document = _zero_document()
    document["agent"]["family"] = "genetic"
    with pytest.raises(ResultFileError, match="agent.family: 'genetic' is not one of"):
        validate_result(document)

    document = _zero_document()
    document["format_version"] = RESULT_FORMAT_VERSION + 1
    (tmp_path / "new.json").write_text(json.dumps(document))
    with pytest.raises(
        ResultFileError,
        match="not a softarm-result file of format_version 1 "
        r"\(format 'softarm-result', format_version 2\)",
    ):
        read_result(tmp_path / "new.json")
    (tmp_path / "cut.json").write_text(json.dumps(document)[:100])
    with pytest.raises(ResultFileError, match="cut.json: not JSON"):
        read_result(tmp_path / "cut.json")


def test_a_result_file_round_trips_to_the_same_run(tmp_path: Path) -> None:
    run = _zero_run("heldout")
    spec = get_agent_spec("zero")
    protocol = task_protocol("heldout", [0], ENV_KWARGS)
    assert protocol["evaluation_seeds"] == list(range(20))
    assert len(protocol["task"]["targets_m"]) == 20
    document = result_document(run, protocol, spec.family, spec.description)
    write_result(tmp_path / "zero.json", document)
    back = read_result(tmp_path / "zero.json")
    assert back == json.loads(json.dumps(document))
    again = agent_run(back)
    assert again.records == run.records  # every episode's figures, bit for bit
    assert summarise(again.records) == summarise(run.records)
    assert (again.agent, again.task, again.run, again.training_samples) == (
        "zero",
        "heldout",
        "zero",
        0,
    )


def test_every_built_in_agent_has_its_family() -> None:
    families = {name: spec.family for name, spec in AGENTS.items()}
    assert families["koopman-mpc"] == families["koopman-mpc-strain-adaptive"] == "koopman"
    assert families["ppo"] == families["sac"] == families["td3"] == "rl"
    assert families["zero"] == families["random"] == "baseline"
    assert families["distilled"] == "distilled"
    schema = json.loads(SCHEMA_PATH.read_text())
    assert schema["properties"]["agent"]["properties"]["family"]["enum"] == list(AGENT_FAMILIES)
    with pytest.raises(ValueError, match="family must be one of"):
        AgentSpec("x", "", lambda c: ConstantAgent(np.zeros(10)), "nothing", "k", family="evo")  # type: ignore[arg-type]


def test_the_protocol_page_defines_every_metric_a_result_file_records() -> None:
    from dataclasses import fields

    from agents.evaluation import EpisodeRecord
    from agents.experiments.result_files import METRICS

    page = (Path(__file__).resolve().parents[2] / "docs" / "protocol.md").read_text()
    table = page.split("## Metrics")[1].split("## Result files")[0]
    recorded = {f.name for f in fields(EpisodeRecord)}
    for name, metric in METRICS.items():
        assert name in recorded  # a metric is a field of every episode record
        assert f"`{name}`" in table and f"| {metric['unit']} |" in table


def test_each_koopman_model_is_a_run_with_its_identification_seeds(
    small_arm_datasets: list[Path], tmp_path: Path
) -> None:
    """Two models of the 20-element arm, each fitted on one dataset (collected with
    seeds 3 and 4): two result files, one row of two runs."""
    from agents.identification import fit_model

    models = []
    for dataset in small_arm_datasets:
        path = tmp_path / f"{dataset.name}.npz"
        fit_model([dataset], "paper").save(path)
        models.append(str(path))
    small = ["--n-elements", "20", "--max-steps", "10", "--tasks", "C"]
    files = tmp_path / "submitted"
    command = ["evaluate", "--agent", "koopman-mpc", "--model", *models, *small]
    assert main([*command, "--benchmark", str(files)]) == 0
    documents = [read_result(files / "koopman-mpc" / "C" / f"{Path(m).name}.json") for m in models]
    assert [d["run"]["seeds"] for d in documents] == [[3], [4]]
    assert {d["run"]["seed_kind"] for d in documents} == {"identification"}
    assert [d["training"]["samples"] for d in documents] == [4 * 500] * 2  # 4 x 5 s at 0.01 s
    assert {d["agent"]["family"] for d in documents} == {"koopman"}

    out = tmp_path / "board"
    assert (
        main(["leaderboard", "--out", str(out), "--agent", "zero", *small, "--results", str(files)])
        == 0
    )
    rows = {r["agent"]: r for r in json.loads((out / "leaderboard.json").read_text())["rows"]}
    assert rows["koopman-mpc"]["runs"] == 2
    finals = [d["summary"]["final_error_m"] for d in documents]
    assert rows["koopman-mpc"]["final_error_m"] == pytest.approx(np.mean(finals), rel=1e-12)
    assert rows["koopman-mpc"]["training_samples_kind"] == "identification samples"


def test_a_seeded_baseline_is_a_run_per_action_seed_on_the_board_and_in_files(
    tmp_path: Path,
) -> None:
    """random with --action-seeds 3: runs seed_0..2 with their own episodes, on the board
    and in result files that give the same row; zero, deterministic, stays one run."""
    small = ["--n-elements", "5", "--max-steps", "10", "--tasks", "C", "--action-seeds", "3"]
    out = tmp_path / "board"
    command = ["leaderboard", "--out", str(out), "--agent", "zero", "--agent", "random"]
    assert main([*command, *small]) == 0
    board = json.loads((out / "leaderboard.json").read_text())
    rows = {r["agent"]: r for r in board["rows"]}
    assert (rows["random"]["runs"], rows["zero"]["runs"]) == (3, 1)
    assert board["config"]["action_seeds"] == [0, 1, 2]
    runs = [r for r in board["runs"] if r["agent"] == "random"]
    assert [r["run"] for r in runs] == ["seed_0", "seed_1", "seed_2"]
    assert len({r["summary"]["final_error_m"] for r in runs}) == 3  # three action streams

    files = tmp_path / "submitted"
    assert main(["evaluate", "--agent", "random", *small, "--benchmark", str(files)]) == 0
    documents = [read_result(files / "random" / "C" / f"seed_{k}.json") for k in range(3)]
    assert [(d["run"]["seeds"], d["run"]["seed_kind"]) for d in documents] == [
        ([k], "action") for k in range(3)
    ]
    resubmitted = tmp_path / "board_from_files"
    command = ["leaderboard", "--out", str(resubmitted), "--agent", "zero"]
    assert main([*command, *small, "--results", str(files)]) == 0
    rows_from_files = {
        r["agent"]: r for r in json.loads((resubmitted / "leaderboard.json").read_text())["rows"]
    }
    assert rows_from_files["random"]["runs"] == 3
    assert rows_from_files["random"]["final_error_m"] == rows["random"]["final_error_m"]


def test_an_rl_runs_file_gives_the_number_the_board_gets_itself(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A tiny PPO run under ``runs/ppo/C/seed_0``: its result file records the training
    (64 env steps, hyperparameters, learning curve), and the row the board makes of the
    file equals the row it makes evaluating the run itself; both at once are refused."""
    import torch

    from agents.rl import train_ppo

    torch.set_num_threads(1)
    tiny = {"n_steps": 32, "batch_size": 32, "n_epochs": 1, "policy_kwargs": {"net_arch": [16]}}
    runs = tmp_path / "runs"
    train_ppo("C", 64, 0, 1, runs / "ppo" / "C" / "seed_0", hyperparams=tiny,
              env_kwargs=ENV_KWARGS, progress_bar=False, eval_freq=32)  # fmt: skip
    files = tmp_path / "submitted"
    small = [*SMALL, "--tasks", "C"]
    assert (
        main(
            ["evaluate", "--agent", "ppo", "--model", str(runs), "--benchmark", str(files), *small]
        )
        == 0
    )
    document = read_result(files / "ppo" / "C" / "seed_0.json")
    training = document["training"]
    assert (training["samples"], training["samples_kind"], training["n_envs"]) == (
        64,
        "env steps",
        1,
    )
    assert training["hyperparams"]["n_steps"] == 32 and training["learning_curve"]
    assert (document["run"]["seeds"], document["run"]["seed_kind"]) == ([0], "training")
    assert document["agent"]["family"] == "rl"

    board = ["leaderboard", "--agent", "zero", *small]
    assert main([*board, "--out", str(tmp_path / "own"), "--agent", f"ppo={runs}"]) == 0
    assert main([*board, "--out", str(tmp_path / "filed"), "--results", str(files)]) == 0
    own, filed = (
        {r["agent"]: r for r in json.loads((tmp_path / b / "leaderboard.json").read_text())["rows"]}
        for b in ("own", "filed")
    )
    assert filed["ppo"]["final_error_m"] == own["ppo"]["final_error_m"]
    assert filed["ppo"]["training_samples"] == own["ppo"]["training_samples"] == 64
    both = [*board, "--out", str(tmp_path / "both"), "--agent", f"ppo={runs}"]
    assert main([*both, "--results", str(files)]) == 2
    assert "the board evaluates run 'seed_0' of ppo on C itself" in capsys.readouterr().err

    # NAME@LABEL files the same run as a row of its own, as --agent sac@600k=... ranks one
    run = runs / "ppo" / "C" / "seed_0"
    labelled = ["evaluate", "--agent", "ppo@long", "--model", str(run), "--benchmark"]
    assert main([*labelled, str(tmp_path / "labelled"), *small]) == 0
    relabelled = read_result(tmp_path / "labelled" / "ppo@long" / "C" / "seed_0.json")
    assert relabelled["agent"]["name"] == "ppo@long"
    assert relabelled["summary"]["final_error_m"] == document["summary"]["final_error_m"]
    beside = [*board, "--out", str(tmp_path / "beside"), "--agent", f"ppo={runs}"]
    assert main([*beside, "--results", str(tmp_path / "labelled")]) == 0
    rows = json.loads((tmp_path / "beside" / "leaderboard.json").read_text())["rows"]
    ranked = {r["agent"]: r["final_error_m"] for r in rows}
    assert ranked["ppo@long"] == ranked["ppo"] == own["ppo"]["final_error_m"]
    with pytest.raises(SystemExit):
        main([*labelled[:2], "ppo@", *labelled[3:], str(tmp_path / "bad"), *small])
    assert "the label after '@' must be letters" in capsys.readouterr().err

    # a row's filed runs share one configuration, as its run folders must: the same
    # file as seed_1 with another n_steps, then with twice the budget, is refused
    mixed = tmp_path / "mixed" / "ppo" / "C"
    mixed.mkdir(parents=True)
    shutil.copy(files / "ppo" / "C" / "seed_0.json", mixed / "seed_0.json")
    for edit, message in [
        ({"hyperparams": {**training["hyperparams"], "n_steps": 64}}, "training: hyperparameters"),
        ({"samples": 128}, "training.samples: 128 and 64 env steps in "),
        ({"samples": 64}, None),
    ]:
        other = copy.deepcopy(document)
        other["run"].update(id="seed_1", seeds=[1])
        other["training"].update(edit)
        (mixed / "seed_1.json").write_text(json.dumps(other))
        out = ["--out", str(tmp_path / "mixed_board"), "--results", str(tmp_path / "mixed")]
        assert main([*board, *out]) == (0 if message is None else 2)
        if message is not None:
            assert message in capsys.readouterr().err
    rows = json.loads((tmp_path / "mixed_board" / "leaderboard.json").read_text())["rows"]
    assert [r["runs"] for r in rows if r["agent"] == "ppo"] == [2]
