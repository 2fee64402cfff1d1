"""The ``softarm`` command: the same subcommands, each help listing the others."""

from __future__ import annotations

import pytest

from agents.cli import build_parser, main

SUBCOMMANDS = [
    "demo",
    "shapes",
    "collect",
    "bench",
    "fit",
    "validate",
    "evaluate",
    "reproduce",
    "train",
    "train-ppo",
    "export-policy",
    "tune",
    "leaderboard",
    "board-page",
    "robustness",
    "limit",
    "export-minari",
    "distill",
]


@pytest.mark.parametrize("command", SUBCOMMANDS)
def test_every_subcommand_help_lists_the_others(
    command: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main([command, "--help"])
    assert exit_info.value.code == 0
    # whitespace dropped: argparse wraps lines, also after a hyphen ("export- policy")
    text = "".join(capsys.readouterr().out.split())
    listed = text.split("othersubcommands:")[1]
    assert all(other in listed for other in SUBCOMMANDS if other != command)


def test_the_subcommands_are_the_published_ones() -> None:
    parser = build_parser()
    [action] = [a for a in parser._actions if a.dest == "command"]
    assert list(action.choices) == SUBCOMMANDS  # type: ignore[union-attr]


def test_choices_come_from_the_registries(capsys: pytest.CaptureFixture[str]) -> None:
    from soft_shape_envs.tasks import TASKS

    assert main(["evaluate", "--agent", "zero", "--target", "W"]) == 2
    assert f"--target must be {', '.join(TASKS)} or" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["evaluate", "--agent", "dqn"])
    from agents.registry import AGENTS

    assert f"unknown agent 'dqn'; registered: {', '.join(AGENTS)}" in " ".join(
        capsys.readouterr().err.split()
    )
    assert "koopman-mpc-adaptive" in AGENTS


def test_evaluate_on_a_perturbed_arm_is_one_command(tmp_path, capsys) -> None:
    import json

    from agents.experiments.evaluate import parse_env_overrides

    assert parse_env_overrides(
        ["gravity=true", "tip_mass_kg=0.05", "damping_model=uniform", "x=[1, 2]", "b=False"]
    ) == {"gravity": True, "tip_mass_kg": 0.05, "damping_model": "uniform", "x": [1, 2], "b": False}
    for bad in (["gravity"], ["=1"], ["a=1", "a=2"]):
        with pytest.raises(ValueError, match="--env"):
            parse_env_overrides(bad)

    finals = {}
    for name, extra in (
        ("nominal", []),
        ("payload", ["--env", "gravity=true", "--env", "tip_mass_kg=2"]),
    ):
        out = tmp_path / f"{name}.json"
        command = ["evaluate", "--agent", "zero", "--target", "C", "--n-elements", "5"]
        assert main([*command, "--max-steps", "20", "--json", str(out), *extra]) == 0
        document = json.loads(out.read_text())
        finals[name] = document["final_error_m"]
    assert document["env_kwargs"]["tip_mass_kg"] == 2 and document["env_kwargs"]["gravity"] is True
    # the payload's weight moved the arm: the zero agent's error changed
    assert finals["payload"] != pytest.approx(finals["nominal"], abs=1e-6)
    # a bad perturbation is a clear error, not a traceback
    assert main([*command, "--env", "tip_mass_kg=-1"]) == 2
    assert "tip_mass_kg" in capsys.readouterr().err
