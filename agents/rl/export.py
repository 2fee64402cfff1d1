"""Publishing a trained RL run: the policy and its normalisation, without what only
training needs.

:func:`export_run` writes a run folder that :meth:`RLAgent.load`, ``softarm evaluate``
and ``softarm leaderboard`` read exactly like the original:

- ``model.zip``: the run's SB3 model zip, entry for entry, except that each optimizer's
  per-parameter state (Adam's moment estimates, twice the weights) is emptied; its
  param groups stay, so SB3's ``load`` accepts the file.
- ``vecnormalize.pkl``: the observation (and reward) statistics, byte for byte.
- ``run.json``: the run's record, plus an ``export`` entry (source folder, the files
  and their sha256).
- ``evaluations.npz``: the learning curve's returns, if the run has one.

``env_steps=N`` exports the checkpoint after ``N`` env steps instead
(``checkpoints/<algo>_<N>_steps.zip`` and its statistics) as the run of an ``N``-step
budget: ``budget`` says ``N``, the learning curve and ``evaluations.npz`` stop at ``N``,
``wall_clock_s`` is the curve point's at ``N`` (None in runs recorded before curve
points kept it), and ``export.snapshot`` names the run's own budget. An off-policy
run whose schedules do not depend on the budget (SB3's default constant learning rate,
SAC's entropy tuning, a buffer no larger than ``N``) is after ``N`` steps of a longer
budget what an ``N``-step run is before its final update, so one long run gives the
rows of both budgets.

Not copied: the replay buffer, ``checkpoints/``, ``best/``, ``tb/``. The model zip keeps
the hyperparameters it was trained with (a SAC run's ``buffer_size``, HER's
``replay_buffer_class``), so a user can continue training from the exported weights
with a new replay buffer.

Both model files use pickle: publish and load only runs you trust.
"""

from __future__ import annotations

import hashlib
import io
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import torch

from agents.rl.run import (
    CHECKPOINT_DIR,
    EVALUATIONS_FILE,
    MODEL_FILE,
    RUN_FILE,
    VECNORMALIZE_FILE,
    CheckpointFiles,
    read_run,
    run_algo,
)
from soft_shape_envs.provenance import atomic_write_bytes, write_json

EXPORT_FORMAT_VERSION = 1
OPTIMIZER_SUFFIX = "optimizer.pth"
"""SB3 stores each optimizer's ``state_dict`` as ``<attribute>.optimizer.pth`` in the zip
(``policy.optimizer.pth``, ``actor.optimizer.pth``, ``ent_coef_optimizer.pth``, ...)."""


def _without_optimizer_state(entry: bytes) -> bytes:
    """An optimizer ``state_dict`` (torch file) with its per-parameter state emptied."""
    state = torch.load(io.BytesIO(entry), map_location="cpu", weights_only=True)
    if not isinstance(state, dict) or "param_groups" not in state:
        raise ValueError("not a torch optimizer state_dict (no param_groups)")
    buffer = io.BytesIO()
    torch.save({"state": {}, "param_groups": state["param_groups"]}, buffer)
    return buffer.getvalue()


def strip_optimizer_state(source: Path, destination: Path) -> None:
    """Copy the SB3 model zip ``source`` to ``destination`` with its optimizers' state
    emptied (every other entry byte for byte), atomically."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(source) as original, zipfile.ZipFile(buffer, "w") as stripped:
        for info in original.infolist():
            data = original.read(info)
            if info.filename.endswith(OPTIMIZER_SUFFIX):
                try:
                    data = _without_optimizer_state(data)
                except Exception as error:  # torch.load can raise anything
                    raise ValueError(f"{source}: entry {info.filename}: {error}") from error
            stripped.writestr(info, data, compress_type=zipfile.ZIP_DEFLATED)
    atomic_write_bytes(destination, lambda handle: handle.write(buffer.getvalue()))


def _copy(source: Path, destination: Path) -> None:
    data = source.read_bytes()
    atomic_write_bytes(destination, lambda handle: handle.write(data))


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _checkpoint_sources(run: Path, record: dict[str, Any], env_steps: int) -> tuple[Path, Path]:
    """The model and statistics of ``run``'s checkpoint after ``env_steps`` env steps."""
    algo = run_algo(record)
    files = CheckpointFiles.of(run / CHECKPOINT_DIR, algo, env_steps)
    if not (files.model.is_file() and files.normalizer.is_file()):
        saved = CheckpointFiles.saved_steps(run / CHECKPOINT_DIR, algo)
        raise ValueError(
            f"{run}: no checkpoint after {env_steps} env steps ({files.model.name} with "
            f"{files.normalizer.name}); its checkpoints are at {saved or 'no step'}"
        )
    return files.model, files.normalizer


def _snapshot_record(record: dict[str, Any], env_steps: int) -> dict[str, Any]:
    """``record`` cut to the run of an ``env_steps`` budget (see the module docstring)."""
    curve = [
        {key: value for key, value in point.items() if key != "final"}
        for point in record.get("learning_curve") or []
        if point["env_steps"] <= env_steps
    ]
    at_end = curve[-1] if curve and curve[-1]["env_steps"] == env_steps else {}
    snapshot = dict(record)
    for key in ("final_evaluation", "env_steps_per_s", "eval_wall_clock_s"):
        snapshot.pop(key, None)
    snapshot.update(
        status="complete",
        budget={"timesteps": env_steps, "env_steps": env_steps},
        learning_curve=curve,
        wall_clock_s=at_end.get("wall_clock_s"),
    )
    return snapshot


def _truncated_evaluations(source: Path, destination: Path, env_steps: int) -> None:
    """``evaluations.npz`` of ``source`` without the evaluations after ``env_steps``."""
    with np.load(source) as saved:
        keep = saved["timesteps"] <= env_steps
        arrays = {name: saved[name][keep] for name in saved.files}
    atomic_write_bytes(destination, lambda handle: np.savez(handle, **arrays))


def export_run(
    run: Path | str, out: Path | str, overwrite: bool = False, env_steps: int | None = None
) -> Path:
    """Export the complete RL run folder ``run`` to ``out`` (see the module docstring).

    Args:
        run: a run folder written by ``softarm train`` whose ``run.json`` says complete
            (with ``env_steps``: any run holding that checkpoint, finished or not).
        out: the exported run folder (created).
        overwrite: replace the files of an existing export in ``out``.
        env_steps: export the checkpoint after this many env steps as the run of that
            budget (None: the final model).

    Returns:
        ``out``.

    Raises:
        RLRunError: ``run`` is not a readable run folder.
        ValueError: the run is not complete, lacks a file or the checkpoint, or ``out``
            holds a model and ``overwrite`` is false.
    """
    run, out = Path(run), Path(out)
    record: dict[str, Any] = dict(read_run(run))
    if env_steps is None:
        if record.get("status") != "complete":
            raise ValueError(
                f"{run / RUN_FILE}: status {record.get('status')!r}; export a complete run"
            )
        model, normalizer = run / MODEL_FILE, run / VECNORMALIZE_FILE
        for path in (model, normalizer):
            if not path.is_file():
                raise ValueError(f"{path}: missing; a complete run folder holds it")
    else:
        model, normalizer = _checkpoint_sources(run, record, env_steps)
    if (out / MODEL_FILE).exists() and not overwrite:
        raise ValueError(f"{out / MODEL_FILE} exists (overwrite to replace it)")
    out.mkdir(parents=True, exist_ok=True)
    strip_optimizer_state(model, out / MODEL_FILE)
    _copy(normalizer, out / VECNORMALIZE_FILE)
    files = [MODEL_FILE, VECNORMALIZE_FILE]
    if (run / EVALUATIONS_FILE).is_file():
        if env_steps is None:
            _copy(run / EVALUATIONS_FILE, out / EVALUATIONS_FILE)
        else:
            _truncated_evaluations(run / EVALUATIONS_FILE, out / EVALUATIONS_FILE, env_steps)
        files.append(EVALUATIONS_FILE)
    export: dict[str, Any] = {
        "format_version": EXPORT_FORMAT_VERSION,
        "source": str(run),
        "removed": "optimizer state, replay buffer, checkpoints, best model, TensorBoard logs",
        "sha256": {name: _sha256(out / name) for name in files},
    }
    if env_steps is not None:
        export["snapshot"] = {
            "env_steps": env_steps,
            "model": model.relative_to(run).as_posix(),
            "run_budget": dict(record.get("budget") or {}),
            "run_status": record.get("status"),
        }
        record = _snapshot_record(record, env_steps)
    record["export"] = export
    write_json(out / RUN_FILE, record, sort_keys=True)
    return out
