"""The docs checked like code: the site builds strictly, loads nothing from the network
and shows its images and tables in a browser; every code block on it runs; the README's
headline table is the published leaderboard's; every public name of the API reference
has a docstring.

Code blocks: Python blocks run page by page (in order, in one process, in a temporary
folder); a shell block is marked ``<!-- test: run -->`` (run as written, it is small),
``<!-- test: small -->`` (run with :data:`SMALL` sizes, in the slow suite, every page's
in nav order in one folder, as a reader following the site would) or ``<!-- test:
parse -->`` (each ``softarm`` line parsed by ``softarm``'s own parser: the Ray cluster
and the full-budget loops).
"""

from __future__ import annotations

import inspect
import json
import os
import re
import shlex
import subprocess
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
sys.path.insert(0, str(DOCS / "gen"))

import browser  # noqa: E402
import macros  # noqa: E402
import readme  # noqa: E402

FENCE = re.compile(
    r"(?:<!-- test: (?P<mark>\w+) -->\n)?^```(?P<lang>\w*)[^\n]*\n(?P<code>.*?)^```",
    re.DOTALL | re.MULTILINE,
)
MARKS = ("run", "small", "parse")
SMALL = {
    "--timesteps": "64",
    "--n-envs": "2",
    "--n-train": "2",
    "--n-val": "1",
    "--duration": "1",
    "--trials": "2",
    "--max-steps": "20",
    "--rl-seeds": "1",
    "--episodes": "1",
    "--repeats": "1",
    "--elements": "10",
    "--num-envs": "1,2",
    "--threads": "1",
}
"""Option values the ``small`` blocks run with."""
SMALL_EXTRA = {
    "collect": ["--n-elements", "10", "--n-train", "2", "--n-val", "1", "--duration", "2"],
    "evaluate": ["--n-elements", "10"],
    "leaderboard": ["--n-elements", "10", "--tasks", "C", "--max-steps", "20"],
    "robustness": ["--n-elements", "10", "--heldout", "1", "--perturbations", "nominal"],
    "train": ["--n-elements", "10", "--eval-freq", "32"],
    "tune": ["--n-elements", "10", "--eval-freq", "32", "--n-envs", "2"],
    "bench env": ["--elements", "10", "--repeats", "1"],
    "bench koopman": ["--repeats", "1"],
    "bench vector": ["--elements", "10", "--num-envs", "1,2", "--repeats", "1"],
}
"""Options a ``small`` command gets beyond its own (the 10-element arm throughout)."""


@dataclass(frozen=True)
class Block:
    page: str
    line: int
    language: str
    mark: str | None
    code: str


def nav_pages() -> list[Path]:
    """The site's pages in nav order (``mkdocs.yml``), then any other page, then the README."""
    config = yaml.safe_load((ROOT / "mkdocs.yml").read_text(encoding="utf-8"))

    def walk(entry: object) -> list[str]:
        if isinstance(entry, str):
            return [entry]
        if isinstance(entry, dict):
            return [p for value in entry.values() for p in walk(value)]
        return [p for item in entry for p in walk(item)] if isinstance(entry, list) else []

    listed = [DOCS / page for page in walk(config["nav"])]
    others = sorted(p for p in DOCS.rglob("*.md") if p not in listed and "gen" not in p.parts)
    return [*listed, *others, ROOT / "README.md"]


def blocks(page: Path) -> list[Block]:
    text = page.read_text(encoding="utf-8")
    return [
        Block(
            page.relative_to(ROOT).as_posix(),
            text[: match.start()].count("\n") + 1,
            match.group("lang"),
            match.group("mark"),
            match.group("code"),
        )
        for match in FENCE.finditer(text)
    ]


ALL_BLOCKS = [block for page in nav_pages() for block in blocks(page)]


def test_every_code_block_is_run_or_parsed() -> None:
    """Each block is Python (run), shell with a mark, TOML that parses, a generated
    file or a text diagram (no command in it); each tutorial file a page shows is run
    by a test."""
    assert len(ALL_BLOCKS) > 20
    for block in ALL_BLOCKS:
        where = f"{block.page}:{block.line}"
        if block.language == "python":
            assert block.mark is None, f"{where}: a Python block always runs"
        elif block.language == "bash":
            assert block.mark in MARKS, f"{where}: mark the shell block with <!-- test: ... -->"
        elif block.language == "toml":
            tomllib.loads(block.code)
        elif block.language == "yaml":
            assert "file_text(" in block.code, f"{where}: a YAML block shows a file"
        elif block.language == "text":
            assert not re.search(r"^\s*(softarm|python|import) ", block.code, re.M), where
        else:
            pytest.fail(f"{where}: a code block of language {block.language!r}")
    tests = "".join(p.read_text(encoding="utf-8") for p in (ROOT / "tests").rglob("*.py"))
    shown = {
        Path(path).name
        for page in nav_pages()
        for path in re.findall(r'\{\{ code\("([^"]+)"', page.read_text(encoding="utf-8"))
    }
    assert shown, "the Extending page shows its tutorial files"
    for name in shown:
        assert name in tests.replace(Path(__file__).read_text(encoding="utf-8"), ""), (
            f"docs/extending/{name} is shown on the site and run by no test"
        )


def shell_commands(code: str) -> list[list[str]]:
    """The commands of a shell block: continuation lines joined, comments dropped, and
    ``for VAR in A B ...`` loops' variables replaced by their first value."""
    variables: dict[str, str] = {}
    commands = []
    for line in code.replace("\\\n", " ").splitlines():
        for loop in re.finditer(r"for (\w+) in (\S+)", line):
            variables[loop.group(1)] = loop.group(2)
        line = re.sub(r"\$(\w+)|\$\(\((.*?)\)\)", lambda m: variables.get(m.group(1), "0"), line)
        for part in re.split(r";|&&|\bdo\b|\bdone\b", line.split(" #")[0]):
            words = shlex.split(part, comments=True)
            if words and words[0] not in ("for", "done"):
                commands.append(words)
    return commands


def test_every_softarm_command_of_the_site_parses() -> None:
    """Each ``softarm`` line of every shell block, whatever its mark, is a valid command
    line of the current parser (so a renamed option fails here); ``make`` lines name
    Makefile targets."""
    from agents.cli import build_parser, plugin_modules
    from agents.registry import AGENTS
    from soft_shape_envs.plugins import load_plugins

    sys.path.insert(0, str(DOCS / "extending"))
    registered = dict(AGENTS)
    try:
        _check_softarm_commands(build_parser, plugin_modules, load_plugins)
    finally:  # the tutorial plugin's agents leave with the test
        AGENTS.clear()
        AGENTS.update(registered)
        sys.modules.pop("plugin_board_agents", None)
        sys.path.remove(str(DOCS / "extending"))


def _check_softarm_commands(build_parser: Any, plugin_modules: Any, load_plugins: Any) -> None:
    targets = set(re.findall(r"^([\w-]+):", (ROOT / "Makefile").read_text(), re.MULTILINE))
    checked = 0
    for block in (b for b in ALL_BLOCKS if b.language == "bash"):
        for words in shell_commands(block.code):
            if words[0] == "make":
                assert words[1] in targets, f"{block.page}:{block.line}: no make target {words}"
            if words[0] != "softarm":
                continue
            try:
                load_plugins(plugin_modules(words[1:]))  # the tutorial's, docs/extending
                build_parser().parse_args(words[1:])
            except SystemExit:
                pytest.fail(f"{block.page}:{block.line}: softarm rejects {shlex.join(words)}")
            checked += 1
    assert checked > 30


def run_page(page: Path, folder: Path, marks: tuple[str, ...]) -> subprocess.CompletedProcess[str]:
    """The page's Python blocks and its shell blocks marked ``marks``, in order, in one
    Python process started in ``folder``."""
    steps = []
    for block in blocks(page):
        if block.language == "python":
            steps.append(("python", block.code, block.line))
        elif block.language == "bash" and block.mark in marks:
            commands = [small(words) if block.mark == "small" else words for words in
                        shell_commands(block.code)]  # fmt: skip
            steps.append(("shell", commands, block.line))
    driver = inspect.cleandoc(
        f"""
        import subprocess, sys
        namespace = {{"__name__": "__main__"}}
        for kind, code, line in {steps!r}:
            print(f"--- {page.name}:{{line}} ({{kind}})", flush=True)
            if kind == "python":
                exec(compile(code, f"{page.name}:{{line}}", "exec"), namespace)
            else:
                for words in code:
                    subprocess.run(words, check=True)
        """
    )
    bin_dir = Path(sys.executable).parent
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
        "PATH": os.pathsep.join([str(bin_dir), os.environ.get("PATH", "")]),
        "OPENBLAS_NUM_THREADS": "1",
        "MPLBACKEND": "Agg",
    }
    return subprocess.run(
        [sys.executable, "-c", driver], cwd=folder, env=env, capture_output=True, text=True
    )


def small(words: list[str]) -> list[str]:
    """``words`` with the :data:`SMALL` sizes and the :data:`SMALL_EXTRA` options."""
    out = list(words)
    for i, word in enumerate(out[:-1]):
        if word in SMALL:
            out[i + 1] = SMALL[word]
    if "--resume" in out:  # train further than the first run's (one PPO rollout, 1024)
        out[out.index("--timesteps") + 1] = "2048"
    command = " ".join(out[1:3]) if out[1] == "bench" else out[1]
    for option, value in zip(*[iter(SMALL_EXTRA.get(command, []))] * 2, strict=True):
        if option not in out:
            out += [option, value]
        else:
            out[out.index(option) + 1] = value
    return out


PAGES_WITH_CODE = [
    page
    for page in nav_pages()
    if any(b.language == "python" or b.mark == "run" for b in blocks(page))
]


@pytest.mark.parametrize("page", PAGES_WITH_CODE, ids=lambda p: p.name)
def test_the_python_blocks_and_run_blocks_of_a_page_run(page: Path, tmp_path: Path) -> None:
    result = run_page(page, tmp_path, ("run",))
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-4000:]


@pytest.mark.slow
def test_the_small_blocks_run_in_nav_order(tmp_path: Path) -> None:
    """Every ``small`` block of the site, a reader's session in one folder."""
    for page in nav_pages():
        if not any(b.mark == "small" for b in blocks(page)):
            continue
        result = run_page(page, tmp_path, ("run", "small"))
        assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-4000:]


# -- numbers: the README's table and the generator's data ------------------------------


def test_the_readme_headline_table_is_the_published_leaderboard() -> None:
    current = (ROOT / "README.md").read_text(encoding="utf-8")
    assert readme.with_headline(current) == current, (
        "README.md's headline table differs from results/leaderboard/leaderboard.json: "
        "run python docs/gen/readme.py"
    )
    assert "| tip |" in current and "**" in current


def test_a_changed_result_fails_the_headline_check(tmp_path: Path) -> None:
    """The drift test: a scratch copy of the leaderboard with one number changed."""
    board = json.loads((ROOT / "results/leaderboard/leaderboard.json").read_text())
    [row] = [r for r in board["rows"] if (r["task"], r["agent"]) == ("C", "koopman-mpc-strain")]
    row["final_error_m_iqm"] = 0.0123
    (tmp_path / "results/leaderboard").mkdir(parents=True)
    (tmp_path / "results/leaderboard/leaderboard.json").write_text(json.dumps(board))
    current = (ROOT / "README.md").read_text(encoding="utf-8")
    macros.load_json.cache_clear()
    fresh = readme.with_headline(current, root=tmp_path)
    assert fresh != current
    [c_line] = [line for line in fresh.splitlines() if line.startswith("| C |")]
    assert "| 1.23 |" in c_line


def test_the_headline_shows_the_run_count_of_a_row_short_of_its_runs(tmp_path: Path) -> None:
    """A row with fewer than 5 runs is marked with its count; the zero baseline's single
    run (deterministic: its row is complete) is not."""
    board = json.loads((ROOT / "results/leaderboard/leaderboard.json").read_text())
    [row] = [r for r in board["rows"] if (r["task"], r["agent"]) == ("C", "koopman-mpc-strain")]
    row["runs"] = 3
    (tmp_path / "leaderboard.json").write_text(json.dumps(board))
    macros.load_json.cache_clear()
    table = macros.headline_table(str(tmp_path / "leaderboard.json"), rl_from=None)
    [rows] = macros.markdown_tables(table)
    strain = {row["task"]: row["koopman-mpc-strain"] for row in rows}
    assert strain["C"].endswith(" (3)")
    assert not strain["S"].endswith(")")
    assert not any(row["zero"].endswith(")") for row in rows)
    # a board whose rows predate their family field: the baseline is still known
    old = macros.headline_table("results/leaderboard_rl/leaderboard.json", rl_from=None)
    assert [r["runs"] for r in macros.load_json("results/leaderboard_rl/leaderboard.json")["rows"]
            if r["agent"] == "zero"] == [1] * 5  # fmt: skip
    [old_rows] = macros.markdown_tables(old)
    assert not any(row["zero"].endswith(")") for row in old_rows)


def test_a_macro_without_its_data_fails_the_build() -> None:
    with pytest.raises(macros.MacroError, match="no file results/missing.json"):
        macros.expand('{{ value("results/missing.json", "x") }}', "page.md")
    with pytest.raises(macros.MacroError, match="selects 0 values|matches no element"):
        macros.expand('{{ value("results/reproduce.json", "tasks[task=Z].final_error_m") }}')
    with pytest.raises(macros.MacroError, match="unknown macro"):
        macros.expand("{{ nothing() }}")


def test_prose_numbers_are_read_from_their_files() -> None:
    """A number the generator quotes is the file's, formatted as asked."""
    document = json.loads((ROOT / "results/reproduce.json").read_text())
    [hold] = [h for h in document["tip_hold"] if h["agent"] == "koopman-mpc-strain-adaptive"]
    text = macros.expand(
        '{{ value("results/reproduce.json", "tip_hold[agent=koopman-mpc-strain-adaptive]'
        '.final_error_m", scale=100, fmt=".2f") }}'
    )
    assert text == f"{hold['final_error_m'] * 100:.2f}"
    rows = json.loads((ROOT / "results/bench_env.json").read_text())["rows"]
    speedups = [r["fused_speedup"] for r in rows]
    assert (
        macros.expand(
            '{{ value_range("results/bench_env.json", "rows[*].fused_speedup", fmt=".1f") }}'
        )
        == f"{min(speedups):.1f}-{max(speedups):.1f}"
    )


def test_the_learning_curves_table_has_every_filed_run_with_its_numbers() -> None:
    """Each result file of the tasks is a line: at each mark the last evaluation since the
    previous one, then its final error."""
    folder = ROOT / "results/leaderboard/submitted"
    files = sorted(f for task in ("tip", "C") for f in folder.glob(f"*/{task}/seed_*.json"))
    assert files, "no filed tip or C run"
    every = 100000
    [header, _, *lines] = macros.learning_curves_table("tip,C", every).splitlines()
    assert len(lines) == len(files)
    marks = [cell.strip() for cell in header.strip("|").split("|")][3:-2]
    for file, line in zip(files, lines, strict=True):
        document = json.loads(file.read_text())
        cells = [cell.strip() for cell in line.strip("|").split("|")]
        assert cells[:3] == [file.parent.parent.name, file.parent.name, file.stem]
        assert cells[-2] == f"{document['summary']['final_error_m'] * 100:.2f}"
        curve = document["training"]["learning_curve"]
        for mark, cell in zip(marks, cells[3:-2], strict=True):
            steps = int(mark.removesuffix("k")) * 1000
            seen = [p["final_error_m"] for p in curve if steps - every < p["env_steps"] <= steps]
            assert cell == (f"{seen[-1] * 100:.1f}" if seen else "-")
    with pytest.raises(macros.MacroError, match="no result file <row>/<Z>/seed_<n>.json"):
        macros.learning_curves_table("Z", every)


def test_the_training_budget_table_sums_each_rows_wall_clock() -> None:
    folder = ROOT / "results/leaderboard/submitted"
    [header, _, *lines] = macros.training_budget_table().splitlines()
    rows = {tuple(c.strip() for c in line.strip("|").split("|")[:2]): line for line in lines}
    for (row, task), line in rows.items():
        documents = [json.loads(f.read_text()) for f in folder.glob(f"{row}/{task}/*.json")]
        cells = [c.strip() for c in line.strip("|").split("|")]
        assert int(cells[3]) == len(documents) > 0
        total_h = sum(d["training"]["wall_clock_s"] for d in documents) / 3600
        assert cells[6] == f"{total_h:.2f}"
    assert len(rows) == len({f.parent for f in folder.glob("*/*/*.json")})


def test_the_split_comparison_has_each_goal_run_on_both_splits(tmp_path: Path) -> None:
    """One line per goal-task run with a training-split file and a held-out result file:
    the IQM, mean and worst final error [cm] of each split's episodes."""
    train, heldout = "results/her_train_split", "results/leaderboard/submitted/sac/heldout"
    runs = sorted(
        f.stem for f in (ROOT / train).glob("seed_*.json") if (ROOT / heldout / f.name).is_file()
    )
    assert runs, "no goal-task run with both files"
    [header, _, *lines] = macros.split_comparison_table().splitlines()
    assert len(lines) == len(runs)
    for run, line in zip(runs, lines, strict=True):
        cells = [c.strip() for c in line.strip("|").split("|")]
        assert cells[0] == run
        for offset, (path, key) in enumerate(
            ((f"{train}/{run}.json", "episodes_detail"), (f"{heldout}/{run}.json", "episodes"))
        ):
            errors = np.sort(
                [e["final_error_m"] * 100 for e in json.loads((ROOT / path).read_text())[key]]
            )
            cut = len(errors) // 4
            expected = [errors[cut : len(errors) - cut].mean(), errors.mean(), errors.max()]
            assert cells[1 + 3 * offset : 4 + 3 * offset] == [f"{x:.2f}" for x in expected]
    with pytest.raises(macros.MacroError, match="no run seed_<n> with both"):
        macros.split_comparison_table(train=str(tmp_path), heldout=heldout)


def test_the_discretisation_is_first_order() -> None:
    """The committed discretisation check: each doubling of the elements halves the
    letters' distance from the fine-rod limit, and the simulated steady state is the
    closed form's (the statics the targets are built from)."""
    rows = json.loads((ROOT / "results/discretisation.json").read_text())["rows"]
    for letter in ("C", "S", "U"):
        errors = {r["n_elements"]: r["statics_to_limit_m"] for r in rows if r["letter"] == letter}
        ratios = np.array([errors[n] / errors[2 * n] for n in (25, 50, 100)])
        assert np.all((ratios > 1.8) & (ratios < 2.4)), (letter, ratios)
    assert max(r["simulated_to_statics_m"] for r in rows) < 2e-4


# -- the README as a front page, the API reference --------------------------------------


def test_the_readme_is_a_front_page_whose_links_exist() -> None:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert len(text.splitlines()) < 150
    assert "make run" in text and "make test" in text
    links = re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", text)
    assert len(links) > 10
    for link in links:
        assert (ROOT / link).exists(), f"README links to {link}, which does not exist"


def api_modules() -> list[str]:
    return [
        name
        for page in sorted((DOCS / "api").glob("*.md"))
        for name in re.findall(r"^::: ([\w.]+)", page.read_text(), re.MULTILINE)
    ]


def undocumented(modules: list[str]) -> list[str]:
    """Public modules, classes, functions, methods and properties of ``modules`` (their
    ``__all__``, else what they define) without a docstring (methods may inherit one)."""
    import importlib

    import griffe

    loader = griffe.GriffeLoader(search_paths=[str(ROOT)])
    for top in {name.split(".")[0] for name in modules}:
        loader.load(top)
    missing = []
    for name in modules:
        module, runtime = loader.modules_collection[name], importlib.import_module(name)
        if not module.docstring:
            missing.append(name)
        public = [n for n, m in module.members.items() if not m.is_alias and n[0] != "_"]
        for member_name in getattr(runtime, "__all__", public):
            member = module.members.get(member_name)
            if member is None or member.is_alias or member.is_module or member.is_attribute:
                continue  # re-exports are checked where defined; constants are not required
            if not member.docstring:
                missing.append(f"{name}.{member_name}")
            if not member.is_class:
                continue
            cls = getattr(runtime, member_name)
            for sub_name, sub in member.members.items():
                plain = sub.is_attribute and "property" not in sub.labels
                if sub_name.startswith("_") or sub.is_alias or plain:
                    continue
                if not inspect.getdoc(getattr(cls, sub_name, None)):
                    missing.append(f"{name}.{member_name}.{sub_name}")
    return missing


def test_every_public_name_of_the_api_reference_has_a_docstring() -> None:
    modules = api_modules()
    assert "soft_shape_envs.arm_shape_v0" in modules and "agents.mpc.settings" in modules
    assert undocumented(modules) == []


# -- the built site, in a browser ---------------------------------------------------------


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The site built strictly into a temporary folder (a warning fails the build)."""
    out = tmp_path_factory.mktemp("site")
    result = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--quiet", "-d", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        env={**os.environ, "NO_MKDOCS_2_WARNING": "1", "OPENBLAS_NUM_THREADS": "1"},
    )
    assert result.returncode == 0, result.stderr[-4000:]
    assert "WARNING" not in result.stderr, result.stderr[-4000:]
    return out


def test_the_site_loads_nothing_from_the_network(site: Path) -> None:
    """No page, stylesheet or script fetches a URL: the site opens from a file offline."""
    fetch = re.compile(
        r"<(?:script|img|link|iframe|source)\b[^>]*\b(?:src|href)=[\"']?(?:https?:)?//"
        r"|url\([\"']?(?:https?:)?//|@import\s+[\"']?(?:url\()?[\"']?(?:https?:)?//",
        re.IGNORECASE,
    )
    files = [p for p in site.rglob("*") if p.suffix in (".html", ".css", ".js")]
    assert len(files) > 20
    for path in files:
        text = path.read_text(encoding="utf-8", errors="replace")
        found = fetch.search(text)
        assert found is None, f"{path.relative_to(site)} loads {text[found.start() :][:120]}"


def test_every_page_of_the_site_is_built(site: Path) -> None:
    for page in nav_pages()[:-1]:
        built = site / page.relative_to(DOCS).with_suffix(".html")
        assert built.is_file(), f"{page} was not built"
        assert "{{" not in built.read_text(encoding="utf-8"), f"{built}: an unexpanded macro"


@pytest.mark.skipif(browser.chromium() is None, reason="chromium is not installed")
@pytest.mark.parametrize(
    ("page", "min_images", "min_tables"),
    [("index.html", 1, 1), ("environments.html", 6, 5), ("results/leaderboard.html", 4, 4)],
)
def test_a_page_shows_its_images_and_tables_in_chromium(
    site: Path, tmp_path: Path, page: str, min_images: int, min_tables: int
) -> None:
    from PIL import Image

    found = browser.content(browser.dump_dom(site / page))
    assert len(found.images) >= min_images and found.tables >= min_tables, vars(found)
    assert found.rows > 3 * min_tables
    for src in found.images:
        assert (site / page).parent.joinpath(src).resolve().is_file(), f"{page}: {src} is missing"
    png = browser.screenshot(site / page, tmp_path / "page.png")
    pixels = np.asarray(Image.open(png).convert("L"), dtype=np.float64)
    assert pixels.shape == (browser.WINDOW[1], browser.WINDOW[0])
    assert pixels.std() > 20  # text, tables and figures, not a blank page
    assert (pixels < 128).mean() > 0.01


def test_an_optional_page_joins_the_nav_once_it_exists(tmp_path: Path) -> None:
    """Pages of other branches (``OPTIONAL_PAGES``) are listed only when present."""
    import hooks

    nav: list[object] = [{"Home": "index.md"}, {"Project": [{"Changelog": "changelog.md"}]}]
    config = {"docs_dir": str(tmp_path), "nav": nav}
    hooks.on_config(config)
    assert nav == [{"Home": "index.md"}, {"Project": [{"Changelog": "changelog.md"}]}]
    (tmp_path / "protocol.md").write_text("# Protocol\n")
    hooks.on_config(config)
    hooks.on_config(config)  # once, however often the config is loaded
    assert nav[1] == {"Benchmark": [{"Benchmark protocol": "protocol.md"}]}
    assert nav[-1] == {"Project": [{"Changelog": "changelog.md"}]}
