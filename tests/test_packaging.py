"""What a wheel install gets: the package data the code reads at run time."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from agents.rl.hyperparams import (
    HYPERPARAMS_DIR,
    hyperparams_path,
    load_hyperparams,
    resolve_hyperparams,
    shipped_hyperparams,
)

ROOT = Path(__file__).resolve().parents[1]


def test_the_wheel_ships_the_hyperparameters_the_letters_and_the_result_schema(
    tmp_path: Path,
) -> None:
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q"]
        + [str(ROOT), "-w", str(tmp_path)],
        check=True,
        cwd=tmp_path,
    )
    (wheel,) = tmp_path.glob("*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for algo in ("ppo", "sac", "td3", "ppo_native8"):
        assert f"agents/rl/hyperparams/{algo}.yml" in names
    assert "soft_shape_envs/data/letters.json" in names
    assert "agents/experiments/result.schema.json" in names
    assert "agents/mpc/data/tip_feedforward.json" in names


def test_a_shipped_name_or_a_path_selects_the_hyperparameter_file(tmp_path: Path) -> None:
    assert {"ppo", "ppo_native8", "sac", "td3"} <= set(shipped_hyperparams())
    native = HYPERPARAMS_DIR / "ppo_native8.yml"
    assert resolve_hyperparams("ppo_native8") == native
    assert resolve_hyperparams("ppo_native8.yml") == native
    assert hyperparams_path("sac") == HYPERPARAMS_DIR / "sac.yml"
    tuned = load_hyperparams("C", resolve_hyperparams("ppo_native8"))
    assert tuned["n_steps"] == 512 and tuned["gamma"] == 0.95  # tuned on C, used on all
    assert load_hyperparams("S", resolve_hyperparams("ppo_native8")) == tuned
    own = tmp_path / "mine.yml"
    own.write_text("default:\n  n_steps: 64\n", encoding="utf-8")
    assert resolve_hyperparams(own) == own
    with pytest.raises(FileNotFoundError, match="shipped name: .*ppo_native8"):
        resolve_hyperparams("ppo_native9")
