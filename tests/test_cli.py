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
    "train-ppo",
    "leaderboard",
]


@pytest.mark.parametrize("command", SUBCOMMANDS)
def test_every_subcommand_help_lists_the_others(
    command: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main([command, "--help"])
    assert exit_info.value.code == 0
    text = " ".join(capsys.readouterr().out.split())  # argparse wraps lines
    listed = text.split("other subcommands:")[1]
    assert all(other in listed for other in SUBCOMMANDS if other != command)


def test_the_subcommands_are_the_published_ones() -> None:
    parser = build_parser()
    [action] = [a for a in parser._actions if a.dest == "command"]
    assert list(action.choices) == SUBCOMMANDS  # type: ignore[union-attr]


def test_choices_come_from_the_registries(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["evaluate", "--agent", "zero", "--target", "W"]) == 2
    assert "--target must be tip, C, S, U, random" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["evaluate", "--agent", "dqn"])
    assert "choose from koopman-mpc, koopman-mpc-strain, ppo, zero, random" in " ".join(
        capsys.readouterr().err.split()
    ).replace("'", "")
