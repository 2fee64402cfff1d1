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

import torch

from agents.rl.run import MODEL_FILE, RUN_FILE, VECNORMALIZE_FILE, read_run
from soft_shape_envs.provenance import atomic_write_bytes, write_json

EVALUATIONS_FILE = "evaluations.npz"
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


def export_run(run: Path | str, out: Path | str, overwrite: bool = False) -> Path:
    """Export the complete RL run folder ``run`` to ``out`` (see the module docstring).

    Args:
        run: a run folder written by ``softarm train`` whose ``run.json`` says complete.
        out: the exported run folder (created).
        overwrite: replace the files of an existing export in ``out``.

    Returns:
        ``out``.

    Raises:
        RLRunError: ``run`` is not a readable run folder.
        ValueError: the run is not complete, lacks a file, or ``out`` holds a model and
            ``overwrite`` is false.
    """
    run, out = Path(run), Path(out)
    record: dict[str, Any] = dict(read_run(run))
    if record.get("status") != "complete":
        raise ValueError(
            f"{run / RUN_FILE}: status {record.get('status')!r}; export a complete run"
        )
    for name in (MODEL_FILE, VECNORMALIZE_FILE):
        if not (run / name).is_file():
            raise ValueError(f"{run / name}: missing; a complete run folder holds it")
    if (out / MODEL_FILE).exists() and not overwrite:
        raise ValueError(f"{out / MODEL_FILE} exists (overwrite to replace it)")
    out.mkdir(parents=True, exist_ok=True)
    strip_optimizer_state(run / MODEL_FILE, out / MODEL_FILE)
    copied = [VECNORMALIZE_FILE] + (
        [EVALUATIONS_FILE] if (run / EVALUATIONS_FILE).is_file() else []
    )
    for name in copied:
        _copy(run / name, out / name)
    files = [MODEL_FILE, *copied]
    record["export"] = {
        "format_version": EXPORT_FORMAT_VERSION,
        "source": str(run),
        "removed": "optimizer state, replay buffer, checkpoints, best model, TensorBoard logs",
        "sha256": {name: _sha256(out / name) for name in files},
    }
    write_json(out / RUN_FILE, record, sort_keys=True)
    return out
