"""The Extending page's tutorials for lifts and QP solvers (``docs/extending/``), followed
from code outside the repository: a plugin module in a temporary folder, reached by
``softarm --plugin``, editing no file of ours. Real physics (a 20-element arm), real
fits, real solvers."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from agents.koopman.edmd import KoopmanModel, ModelFileError
from agents.mpc.qp import shifted_plan
from soft_shape_envs.config import RodConfig
from soft_shape_envs.statics import steady_tracking_points

DOCS = Path(__file__).resolve().parents[2] / "docs" / "extending"
"""The Extending page's tutorial modules (``docs/extending.md`` shows them)."""

SOLVER_LOG_PLUGIN = """
    '''The Extending page's solver, appending what each solve received and returned to
    the file $SOLVER_LOG.'''
    import json
    import os

    import numpy as np

    from agents.mpc.qp import register_solver
    from plugin_solver import ProjectedGradient


    class LoggedProjectedGradient(ProjectedGradient):
        def objective(self, x, q):
            return float(0.5 * x @ self.H @ x + q @ x)

        def solve(self, q, warm_start=None):
            result = super().solve(q, warm_start)
            x = result.x
            with open(os.environ["SOLVER_LOG"], "a") as log:
                start = None if warm_start is None else warm_start.primal.tolist()
                optimum = self.objective(x, q)  # cost above the optimum: from the start
                entry = {"solver": id(self), "warm_start": start, "x": x.tolist(),  # and cold
                         "iterations": result.iterations,
                         "cold_gap": self.objective(0 * q, q) - optimum,
                         "start_gap": self.objective(np.array(start or 0 * q), q) - optimum}
                log.write(json.dumps(entry) + "\\n")
            return result


    register_solver("projected-gradient-logged", LoggedProjectedGradient)
"""


def _softarm(folder: Path, *args: str, **env: str) -> subprocess.CompletedProcess[str]:
    """``softarm ARGS`` in a fresh process, with ``folder`` (the plugin) on the path."""
    root = Path(__file__).resolve().parents[2]
    path = os.pathsep.join([str(folder), str(root), os.environ.get("PYTHONPATH", "")])
    result = subprocess.run(
        [sys.executable, "-m", "agents.cli", *args],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": path, **env},
        timeout=600,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    return result


def test_plugin_lifts_are_fitted_by_softarm_fit_and_controlled_by_softarm_evaluate(
    tmp_path: Path, small_arm_datasets: list[Path]
) -> None:
    shutil.copy(DOCS / "plugin_lift.py", tmp_path)
    plugin = ("--plugin", "plugin_lift")
    # a reachable shape: the steady state of a constant action, 33 cm from straight
    action = np.array([0.3, 0.2, -0.1, 0.25, 0.1, -0.2, 0.1, 0.15, -0.1, 0.05])
    target = tmp_path / "target.npy"
    np.save(target, steady_tracking_points(RodConfig(n_elements=20), action, 1000.0)[1:])
    errors = {}
    for lift, n_features in (("centroid", 2 * 21 + 10 + 1), ("centroid-tip-axis", 53 + 3)):
        model_path, report = tmp_path / f"{lift}.npz", tmp_path / f"{lift}.json"
        data = [str(d) for d in small_arm_datasets]
        _softarm(tmp_path, *plugin, "fit", *data, "--lift", lift, "--out", str(model_path))
        with np.load(model_path) as saved:  # this process has not loaded the plugin
            metadata = json.loads(str(saved["metadata_json"]))
            assert saved["A"].shape == (n_features, n_features)
        assert metadata["lift"] == lift
        assert [b["name"] for b in metadata["outputs"]] == ["positions", "centroid"]

        evaluate = ("evaluate", "--model", str(model_path), "--target", str(target))
        _softarm(tmp_path, *plugin, *evaluate, "--n-elements", "20", "--max-steps", "60",
                 "--json", str(report))  # fmt: skip
        document = json.loads(report.read_text())
        assert document["agent"] == "koopman-mpc"  # the plain agent: no subclass, no row
        assert document["solver_failures"] == 0
        errors[lift] = document["episodes_detail"][0]["errors_m"]
    assert metadata["observable"]["type"] == "concat"
    assert metadata["observable"]["parts"][1]["function"] == "plugin_lift.tip_axis"
    with pytest.raises(ModelFileError, match="softarm --plugin MODULE"):
        KoopmanModel.load(tmp_path / "centroid-tip-axis.npz")  # needs its feature function
    # measured: 33.2 cm -> 1.36 cm (the paper's lift on this data: the same) and 13.6 cm
    # (the orientation features cost accuracy on this small data set)
    assert errors["centroid"][0] > 0.3 and errors["centroid"][-1] < 0.02
    assert errors["centroid-tip-axis"][-1] < 0.5 * errors["centroid-tip-axis"][0]


def test_a_plugin_solver_chosen_by_mpc_solver_gets_the_warm_start_across_rebuilds(
    tmp_path: Path, small_arm_paper_model: KoopmanModel
) -> None:
    shutil.copy(DOCS / "plugin_solver.py", tmp_path)
    (tmp_path / "plugin_solver_log.py").write_text(textwrap.dedent(SOLVER_LOG_PLUGIN))
    model_path, log = tmp_path / "paper.npz", tmp_path / "solves.jsonl"
    small_arm_paper_model.save(model_path)
    _softarm(
        tmp_path,
        *("--plugin", "plugin_solver_log", "evaluate", "--agent", "koopman-mpc-adaptive"),
        *("--model", str(model_path), "--target", "C", "--n-elements", "20"),
        *("--max-steps", "45", "--mpc-solver", "projected-gradient-logged"),
        SOLVER_LOG=str(log),
    )
    solves = [json.loads(line) for line in log.read_text().splitlines()]
    assert len(solves) == 45
    instances = list(dict.fromkeys(s["solver"] for s in solves))
    # the adaptive agent re-condenses every 10 steps once its model changed: new solvers
    assert len(instances) >= 3
    assert solves[0]["warm_start"] is None  # the episode's first solve starts cold
    for previous, current in zip(solves, solves[1:], strict=False):
        # every later solve, the first of a rebuilt solver included, starts from the
        # previous solution shifted one step
        expected = shifted_plan(np.array(previous["x"]), 10)
        np.testing.assert_array_equal(current["warm_start"], expected)
    firsts = [next(s for s in solves if s["solver"] == i) for i in instances[1:]]
    assert all(s["warm_start"] is not None for s in firsts)
    # a rebuilt solver's start is nearer the optimum than a cold start (the objective of
    # the plan it starts from), and its solves converge (< 50000 iterations)
    assert all(s["start_gap"] < 0.5 * s["cold_gap"] for s in firsts)
    assert max(s["iterations"] for s in solves) < 50000
