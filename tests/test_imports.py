"""Install layers and the import graph: what each import pulls in, and no cycles."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("soft_shape_envs", "agents")


def run_fresh(code: str) -> str:
    """Run ``code`` in a fresh interpreter (nothing imported yet); return its stdout."""
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=False
    )
    assert result.returncode == 0, result.stderr
    return result.stdout.strip()


def heavy_modules_after(code: str) -> list[str]:
    probe = (
        f"{code}\nimport sys\n"
        "print(sorted({m.split('.')[0] for m in sys.modules} & "
        "{'torch', 'stable_baselines3', 'osqp', 'qpsolvers', 'tensorboard'}))"
    )
    return list(ast.literal_eval(run_fresh(probe).splitlines()[-1]))


def test_env_suite_needs_no_torch_sb3_or_qp_solver() -> None:
    code = (
        "import gymnasium as gym, soft_shape_envs\n"
        "env = gym.make('SoftArmShape-v0', n_elements=5)\n"
        "env.reset(seed=0)\n"
        "env.step(env.action_space.sample())"
    )
    assert heavy_modules_after(code) == []


def test_agents_import_needs_no_torch() -> None:
    modules = "agents, agents.cli, agents.experiments.report, agents.rl.run, agents.rl.hyperparams"
    assert heavy_modules_after(f"import {modules}") == []


def test_module_id_form_registers_in_a_fresh_process() -> None:
    code = (
        "import gymnasium as gym\n"
        "assert 'SoftArmShape-v0' not in gym.registry\n"
        "env = gym.make('soft_shape_envs:SoftArmShape-v0', n_elements=5)\n"
        "print(env.spec.id, env.spec.max_episode_steps)"
    )
    assert run_fresh(code) == "SoftArmShape-v0 300"


def test_importing_the_package_registers_the_env() -> None:
    code = (
        "import gymnasium as gym\n"
        "before = 'SoftArmShape-v0' in gym.registry\n"
        "import soft_shape_envs\n"
        "gym.register_envs(soft_shape_envs)\n"
        "print(before, 'SoftArmShape-v0' in gym.registry)"
    )
    assert run_fresh(code) == "False True"


# -- the import graph ------------------------------------------------------------------


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def import_graph() -> dict[str, set[str]]:
    """Every module of the two packages -> the project modules it imports (anywhere in
    the file, lazy imports inside functions included)."""
    files = {module_name(p): p for package in PACKAGES for p in (ROOT / package).rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for name, path in files.items():
        edges: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                targets = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            for target in targets:
                if target in files and target != name:
                    edges.add(target)
        graph[name] = edges
    return graph


def external_imports(package: str) -> set[str]:
    found = set()
    for path in (ROOT / package).rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                found |= {alias.name.split(".")[0] for alias in node.names}
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                found.add(node.module.split(".")[0])
    return found


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}  # 1: on the stack, 2: done
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for child in sorted(graph[node]):
            if state.get(child) == 1:
                return stack[stack.index(child) :] + [child]
            if child not in state:
                cycle = visit(child)
                if cycle:
                    return cycle
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state:
            cycle = visit(node)
            if cycle:
                return cycle
    return None


def test_the_import_graph_finds_a_planted_cycle() -> None:
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None


def test_no_import_cycle_in_the_packages() -> None:
    graph = import_graph()
    assert "agents.cli" in graph and "agents.experiments.reproduce" in graph
    assert find_cycle(graph) is None


def test_layers_import_downward_only() -> None:
    graph = import_graph()
    for name, edges in graph.items():
        if name.startswith("soft_shape_envs"):
            assert not any(e.startswith("agents") for e in edges), (name, edges)
        if not name.startswith("agents.cli"):
            assert not any(e.startswith("agents.cli") for e in edges), (name, edges)


def test_agents_never_import_elastica() -> None:
    assert "elastica" not in external_imports("agents")
    assert "elastica" in external_imports("soft_shape_envs")  # the probe sees imports
