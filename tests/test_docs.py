"""The documentation site (docs/) and the README.

* The site builds strictly (``sphinx-build -W --keep-going``: a warning, a broken cross-reference
  or a failing tutorial cell fails it), once per session, into a temporary folder.
* Every internal link and image of the built HTML resolves (file and anchor).
* Each env page agrees with the env and with ``SlungLoadEnv``'s docstring (spaces, ids,
  arguments); the docstring agrees with the env's signature and spaces.
* The API reference has every name in ``__all__`` of each public module.
* Every ``python`` block of the README and the docs runs; every ``bash`` command is either run
  here or named with the test that runs it.
* The README: at most 250 lines, the quick start as it was, its headline rows equal to the
  generated table, its relative links resolve.
* Headless Chromium opens three built pages: every image loaded, no console error, screenshots.

Without Sphinx (or Chromium) these tests skip outside CI; in CI (``CI=true``) they fail.
"""

from __future__ import annotations

import html
import importlib
import json
import os
import re
import shutil
import subprocess
import sys
import time
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urlsplit

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
README = ROOT / "README.md"
IN_CI = os.environ.get("CI") == "true"
sys.path.insert(0, str(DOCS / "_ext"))


def _require(module: str):
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError:
        if IN_CI:
            raise
        pytest.skip(f"{module} is not installed (pip install -e '.[rl,docs]'); CI installs it and runs this test")


# ------------------------------------------------------------------------------------------------
# The build
@pytest.fixture(scope="session")
def site(tmp_path_factory) -> Path:
    """The site, built strictly. ``SLUNGLOAD_DOCS_HTML`` names an already built one (local reruns)."""
    given = os.environ.get("SLUNGLOAD_DOCS_HTML")
    if given:
        return Path(given)
    _require("sphinx")
    _require("myst_nb")
    out = tmp_path_factory.mktemp("docs")
    env = dict(os.environ, MPLBACKEND="Agg", SDL_VIDEODRIVER="dummy")
    start = time.perf_counter()
    run = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-b", "html", "-d",
                          str(out / "doctrees"), str(DOCS), str(out / "html")],
                         capture_output=True, text=True, timeout=900, env=env, cwd=ROOT)
    seconds = time.perf_counter() - start
    assert run.returncode == 0, f"sphinx-build -W failed:\n{run.stdout[-6000:]}\n{run.stderr[-12000:]}"
    print(f"docs built in {seconds:.0f} s")
    return out / "html"


class _Links(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.links: list[str] = []
        self.ids: set[str] = set()

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if "id" in a:
            self.ids.add(a["id"])
        if tag == "a" and a.get("name"):
            self.ids.add(a["name"])
        for key in ("href", "src"):
            if a.get(key) and not (tag == "link" and a.get("rel") in ("preconnect",)):
                self.links.append(a[key])


def _parse(path: Path) -> _Links:
    parser = _Links()
    parser.feed(path.read_text(encoding="utf-8"))
    return parser


def test_internal_links_and_images_resolve(site):
    pages = sorted(site.rglob("*.html"))
    assert len(pages) > 30
    parsed = {p: _parse(p) for p in pages}
    broken = []
    checked = 0
    for page, links in parsed.items():
        for link in links.links:
            parts = urlsplit(link)
            if parts.scheme or link.startswith("//") or link.startswith("mailto:"):
                continue
            target = page if not parts.path else (page.parent / unquote(parts.path)).resolve()
            if target.is_dir():
                target = target / "index.html"
            checked += 1
            if not target.exists():
                broken.append(f"{page.relative_to(site)}: {link} (no file)")
            elif parts.fragment and target.suffix == ".html":
                ids = parsed[target].ids if target in parsed else _parse(target).ids
                if unquote(parts.fragment) not in ids:
                    broken.append(f"{page.relative_to(site)}: {link} (no anchor)")
    assert checked > 500
    assert not broken, "\n".join(broken[:50])


def test_executed_pages_show_their_outputs_and_figures(site):
    """The executed pages carry their cells' outputs, and the figures the cells draw."""
    expected_images = {"getting-started": 1, "tutorials/first-env": 1, "tutorials/apg": 0, "tutorials/gradients": 0,
                       "training": 0}
    for page, images in expected_images.items():
        text = (site / f"{page}.html").read_text(encoding="utf-8")
        assert text.count('class="cell_output') >= 2, page
        assert len(re.findall(r"<img [^>]*src=\"[^\"]+\.png\"", text)) >= images, page
    apg = (site / "tutorials" / "apg.html").read_text(encoding="utf-8")
    assert re.search(r"reference: 100 episodes, RMSE 0\.1920 \[", apg)  # the suite's reference, as in rl-baselines
    assert "at 95 % confidence this run" in apg


# ------------------------------------------------------------------------------------------------
# Environment pages
def _spec_tools():
    _require("sphinx")
    import slungload_docs

    return slungload_docs


def test_docstring_agrees_with_the_env():
    """The specification (the docstring, rendered on every env page) states the env's real
    arguments, action space and observation sizes."""
    import gymnasium as gym

    docs = _spec_tools()
    from slungload_gym import SlungLoadEnv

    documented = docs.docstring_arguments(SlungLoadEnv)
    actual = docs.constructor_arguments(SlungLoadEnv)
    # every argument is documented; every argument the docstring defines exists
    assert not set(actual) - docs.docstring_mentions(SlungLoadEnv), sorted(set(actual) - docs.docstring_mentions(SlungLoadEnv))
    assert not set(documented) - set(actual), sorted(set(documented) - set(actual))
    assert len(documented) >= 25
    sections = docs.docstring_sections(SlungLoadEnv)
    for heading in ("Description", "Action Space", "Observation Space", "Rewards", "Starting State", "Episode End",
                    "Info", "Arguments", "Version History"):
        assert heading in sections, heading
    env = gym.make("slungload_gym/SlungLoad-v1")
    box = re.search(r"``Box\((-?\d+), (-?\d+), \((\d+),\), (\w+)\)``", sections["Action Space"])
    low, high, dim, dtype = box.groups()
    assert (float(low), float(high), int(dim), dtype) == (float(env.action_space.low.min()),
                                                           float(env.action_space.high.max()),
                                                           env.action_space.shape[0], str(env.action_space.dtype))
    sizes = re.search(r"(\d+) entries, or (\d+) with the attitude lag", sections["Observation Space"]).groups()
    lag = gym.make("slungload_gym/SlungLoad-v1", attitude_gain=2.5)
    assert (int(sizes[0]), int(sizes[1])) == (env.observation_space.shape[0], lag.observation_space.shape[0])
    hybrid = gym.make("slungload_gym/SlungLoad-v1", cable_model="hybrid")
    assert "one more entry comes last (index 12" in sections["Observation Space"]
    assert hybrid.observation_space.shape[0] == env.observation_space.shape[0] + 1
    rows = re.findall(r"^\| (\d+)–(\d+) +\|", sections["Observation Space"], flags=re.M)
    assert [(int(a), int(b)) for a, b in rows] == [(0, 2), (3, 5), (6, 8), (9, 11), (12, 14)]
    # The truncation lengths the docstring states are the registered ones.
    import slungload_gym

    stated = {("slungload_gym/" + (k if k == "SlungLoad-v1" else f"SlungLoad{k}-v1")): int(v)
              for k, v in re.findall(r"(SlungLoad-v1|Square|Circle|Velocity) (\d+) =", sections["Episode End"])}
    assert stated == {i: gym.spec(i).max_episode_steps for i in slungload_gym.ENV_IDS if i.endswith("-v1")}
    assert "the v2 ids alike" in " ".join(sections["Episode End"].split())
    assert all(gym.spec(i).max_episode_steps == gym.spec(i[:-1] + "1").max_episode_steps
               for i in slungload_gym.ENV_IDS if i.endswith("-v2"))
    # Every registered version is in the Version History, and in the changelog's id history with
    # every name the Version History gives.
    changelog = (DOCS / "changelog.md").read_text(encoding="utf-8")
    history = changelog.split("## Environment ids: version history", 1)[1]
    for env_id in docs.env_ids():
        version = env_id.rsplit("-", 1)[1]
        assert f"* {version}:" in sections["Version History"], version
        assert f"### {version}" in history, version
    tokens = set(re.findall(r"``([^`]+)``", sections["Version History"]))
    assert len(tokens) > 8
    assert not [t for t in tokens if f"`{t}`" not in history]


def test_env_pages_match_env_and_docstring(site):
    """One built page per registered id (and the hybrid page); each shows the env's real spaces,
    its id and registered arguments, every constructor argument and every docstring section."""
    import gymnasium as gym

    docs = _spec_tools()
    from slungload_gym import SlungLoadEnv

    ids = docs.env_ids()
    assert ids == list(importlib.import_module("slungload_gym").ENV_IDS)
    sections = docs.docstring_sections(SlungLoadEnv)
    entries = [(docs.page_name(i), i, {}) for i in ids] + [docs.HYBRID]
    for name, env_id, kwargs in entries:
        page = site / "environments" / "generated" / f"{name}.html"
        assert page.exists(), page
        text = " ".join(html.unescape(re.sub(r"<[^>]+>", "", page.read_text(encoding="utf-8"))).split())
        text = text.replace("\u2019", "'").replace("\u201c", '"').replace("\u201d", '"')  # Sphinx's smart quotes
        env = gym.make(env_id, **kwargs)
        lag = gym.make(env_id, attitude_gain=2.5, **kwargs)
        assert env_id in text
        assert " ".join(repr(env.action_space).split()) in text, (name, repr(env.action_space))
        assert " ".join(repr(env.observation_space).split()) in text, (name, repr(env.observation_space))
        assert " ".join(repr(lag.observation_space).split()) in text
        assert f"max_episode_steps={gym.spec(env_id).max_episode_steps}" in text
        assert repr(gym.spec(env_id).kwargs) in text
        for argument in docs.constructor_arguments(SlungLoadEnv):
            assert argument in text, (name, argument)
        for heading in sections:
            if heading != "Summary" and (heading != "Hybrid cable" or kwargs):
                assert heading in text, (name, heading)
        assert sections["Summary"] in text
        # a sentence from each section, as rendered (the docstring is the page's source)
        for heading, body in sections.items():
            if heading == "Hybrid cable" and not kwargs:
                continue
            words = re.sub(r"[`*|]", "", body.split("\n\n")[0]).split()[:6]
            assert " ".join(words) in text, (name, heading, words)
        images = re.findall(r'<img [^>]*src="([^"]+)"', page.read_text(encoding="utf-8"))
        assert [Path(i).name for i in images] == [f"{name}.png"], images  # the frame this env rendered
        assert (page.parent / images[0]).resolve().stat().st_size > 5_000


def test_environment_index_lists_every_id():
    """The index's table names every registered id, its page and its episode length."""
    import gymnasium as gym

    docs = _spec_tools()
    index = (DOCS / "environments" / "index.md").read_text(encoding="utf-8")
    rows = {r[0].split("`")[1]: r for r in _table_rows(index)[1:] if "`" in r[0] and "/" in r[0]}
    assert set(rows) == set(docs.env_ids())
    for env_id, row in rows.items():
        assert f"(generated/{docs.page_name(env_id)}.md)" in row[0]
        assert row[2].startswith(f"{gym.spec(env_id).max_episode_steps} steps"), row


def test_env_page_changes_with_the_docstring(monkeypatch):
    """The page is made from the docstring: a changed docstring changes the page (so they cannot drift)."""
    docs = _spec_tools()
    from slungload_gym import SlungLoadEnv

    before = docs.env_page("slungload_gym/SlungLoad-v1")
    monkeypatch.setattr(SlungLoadEnv, "__doc__", SlungLoadEnv.__doc__.replace("## Rewards", "## Rewards\n\n    MARKER 42."))
    after = docs.env_page("slungload_gym/SlungLoad-v1")
    assert "MARKER 42." not in before and "MARKER 42." in after


# ------------------------------------------------------------------------------------------------
# API reference
def test_api_reference_has_every_public_name(site):
    _require("sphinx")
    from sphinx.util.inventory import InventoryFile

    docs = _spec_tools()
    with open(site / "objects.inv", "rb") as f:
        inventory = InventoryFile.load(f, "", lambda base, uri: uri)
    documented = {name for kind in inventory.values() if hasattr(kind, "keys") for name in kind.keys()} \
        if isinstance(inventory, dict) else {item.name for item in inventory}
    modules = docs.public_modules()
    assert {"slungload_gym", "slungload_gym.env", "slungload_gym.torch_env", "slungload_baselines.reference",
            "slungload_train.apg"} <= set(modules)
    missing = []
    for module_name in modules:
        module = importlib.import_module(module_name)
        assert module_name in documented, module_name
        assert (site / "api" / "generated" / f"{module_name}.html").exists()
        for name in module.__all__:
            home = docs.defining_module(module, name)
            if f"{home}.{name}" not in documented:
                missing.append(f"{module_name}.{name}")
    assert not missing, missing


# ------------------------------------------------------------------------------------------------
# Code blocks
FENCE = re.compile(r"^```(\w+)[^\n]*\n(.*?)^```", flags=re.M | re.S)
# bash commands not run here, with the test or CI step that runs them.
COVERED = {
    "bash scripts/test.sh": "CI itself (.ci/run calls it)",
    "python3 -m venv .venv && .venv/bin/pip install -q -e \".[plot]\" && .venv/bin/slungload demo":
        "the install: CI's fresh venv; slungload demo: tests/test_cli.py",
    "pip install -c constraints.txt -e \".[rl,docs]\" && sphinx-build -W --keep-going -b html docs docs/_build/html":
        "this file's site fixture (the same build)",
    "slungload train ": "tests/test_train_smoke.py, tests/test_apg.py (short runs of the same entry)",
    "slungload evaluate --policy runs/": "tests/test_suite_evaluate.py (the same entry on shipped checkpoints)",
    "slungload evaluate --policy reference": "tests/test_suite_evaluate.py (main(['--policy', 'reference', ...]))",
    "slungload sweep ": "tests/test_sweep.py (SQLite in-process; PostgreSQL workers)",
    "createdb ": "tests/test_sweep.py via scripts/postgres.sh (a throwaway server)",
    "python -m slungload_train.ship --reevaluate --tables": "tests/test_suite_evaluate.py (ship --tables on copies)",
    "python -m slungload_train.ship --tables": "tests/test_suite_evaluate.py::test_ship_tables_regenerates_docs_blocks",
    "slungload analyze --out ": "tests/test_analysis.py and tests/test_cli.py",
    "slungload analyze --team ": "tests/test_team_control.py::test_analyze_team_command_prints_the_package_eigenvalues",
    "slungload demo --team ": "tests/test_team_control.py::test_demo_team_command_writes_the_plot_and_metrics",
    "slungload evaluate --policy baselines/checkpoints/": "tests/test_train_smoke.py (re-evaluates every shipped checkpoint)",
    "python -m pytest tests/": "CI itself",
    ".venv/bin/pip install -q -c constraints.txt torch==2.13.0": "scripts/test.sh (the same two installs)",
    "pip install -e '.[rl,mpc]'": "the install: CI's fresh venv (.[rl,dev] includes osqp)",
    "slungload evaluate --policy lqr,mpc": "tests/test_model_based.py::test_cli_evaluates_lqr_and_mpc_as_documented",
    "pytest tests/test_model_based.py": "CI itself",
    "python3 -m venv .venv && .venv/bin/pip install -q -e \".[plot]\"  ": "the install: CI's fresh venv",
}
# bash commands that no test runs, with the reason; the list is short and each is stated here.
NOT_RUN = {
    "python -m slungload_train.ship runs/": "ships a trained run: minutes of evaluation per run; its table writers are tested",
    "python -m slungload_baselines.tune_model_based": "the weights search (about 8 min); tests/test_model_based.py "
                                                      "re-evaluates the stored weights' rows",
    "OPENBLAS_NUM_THREADS=1 python -m slungload_train.ship --model-based": "700 episodes per controller (about 4 min); "
                                                                           "10 of them are re-run by tests/test_model_based.py",
    "OPENBLAS_NUM_THREADS=1 python benchmarks/mpc_solve.py": "a timing benchmark (minutes); its constraint check runs on "
                                                             "300 states in tests/test_model_based.py",
}
RUN = ("slungload --version",)


def _markdown_files() -> list[Path]:
    skip = ("_build", "jupyter_execute", "generated")
    files = [README] + sorted(p for p in DOCS.rglob("*.md") if not any(s in p.parts for s in skip))
    return files


def _blocks(path: Path, language: str) -> list[str]:
    return [m.group(2) for m in FENCE.finditer(path.read_text(encoding="utf-8")) if m.group(1) == language]


def _commands(block: str) -> list[str]:
    text = re.sub(r"\\\n\s*", " ", block)
    return [line.split("  #")[0].strip() for line in text.splitlines() if line.strip() and not line.lstrip().startswith("#")]


def test_every_bash_command_is_run_or_covered():
    uncovered = []
    for path in _markdown_files():
        for block in _blocks(path, "bash"):
            for command in _commands(block):
                if command.startswith(RUN) or any(command.startswith(prefix.strip()) for prefix in {**COVERED, **NOT_RUN}):
                    continue
                uncovered.append(f"{path.relative_to(ROOT)}: {command}")
    assert not uncovered, "\n".join(uncovered)


def test_cheap_bash_commands_run():
    """The commands of RUN that the docs show run for real, with the output the docs state."""
    import slungload_gym

    shown = [c for p in _markdown_files() for b in _blocks(p, "bash") for c in _commands(b) if c.startswith(RUN)]
    assert "slungload --version" in shown
    slungload = shutil.which("slungload", path=str(Path(sys.executable).parent)) or "slungload"
    for command in set(shown):
        out = subprocess.run([slungload, *command.split()[1:]], capture_output=True, text=True, timeout=120)
        assert out.returncode == 0, (command, out.stderr)
        assert out.stdout.strip() == f"slungload {slungload_gym.__version__}"


def test_python_blocks_run(tmp_path):
    """Every ``python`` fence of the README and of the docs (not the executed ``{code-cell}``s,
    which the build runs), each file's blocks in order in one namespace, in a subprocess."""
    blocks = {p: _blocks(p, "python") for p in _markdown_files()}
    blocks = {p: b for p, b in blocks.items() if b}
    assert README in blocks and len(blocks[README]) == 3
    for path, code in blocks.items():
        script = tmp_path / f"{path.stem}.py"
        script.write_text("import gymnasium as gym\nimport slungload_gym\n\n" + "\n\n".join(code), encoding="utf-8")
        run = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300,
                             cwd=tmp_path, env=dict(os.environ, MPLBACKEND="Agg"))
        assert run.returncode == 0, f"{path.relative_to(ROOT)}:\n{run.stderr[-4000:]}"


# ------------------------------------------------------------------------------------------------
# The README
QUICK_START = '''```bash
# 1. Set up, then fly the paper's controller on the default task: prints metrics, writes outputs/demo/demo.png
python3 -m venv .venv && .venv/bin/pip install -q -e ".[plot]" && .venv/bin/slungload demo

# 2. Set up everything (CPU torch pinned by constraints.txt, SB3, test tools) and run the whole test suite
bash scripts/test.sh
```'''


def test_readme_fits_and_keeps_the_quick_start():
    text = README.read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 250
    assert QUICK_START in text
    assert QUICK_START in (DOCS / "getting-started.md").read_text(encoding="utf-8")
    for target in re.findall(r"\]\(([^)#]+)\)", text):
        if not urlsplit(target).scheme:
            assert (ROOT / target).exists(), target


def _table_rows(text: str) -> list[list[str]]:
    return [[c.strip() for c in line.strip().strip("|").split("|")] for line in text.splitlines()
            if line.startswith("|") and not line.startswith("|---")]


def test_readme_headline_rows_are_the_generated_table():
    from slungload_train.ship import TABLES_PAGE, generated_block

    generated = _table_rows(generated_block(TABLES_PAGE.read_text(encoding="utf-8"), "readme"))
    header, rows = generated[0], {(r[0], r[1]): r for r in generated[1:]}
    readme = README.read_text(encoding="utf-8").split("## Headline results", 1)[1].split("\n## ", 1)[0]
    head, *lines = _table_rows(readme)
    assert len(lines) == 5
    for line in lines:
        source = rows[(line[0], line[1])]
        for column, cell in zip(head, line):
            assert cell == source[header.index(column)], (line[:2], column)


def test_version_is_one_string():
    from importlib.metadata import version

    import slungload_gym

    assert version("slungload-gym") == slungload_gym.__version__
    pyproject = (ROOT / "pyproject.toml").read_text(encoding="utf-8")
    assert 'dynamic = ["version"]' in pyproject and 'version = {attr = "slungload_gym.__version__"}' in pyproject
    from slungload_gym.cli import main

    with pytest.raises(SystemExit) as stop:
        main.__globals__["build_parser"]().parse_args(["--version"])
    assert stop.value.code == 0


# ------------------------------------------------------------------------------------------------
# A real browser
BROWSER_PAGES = {"home": "index.html", "env": "environments/generated/SlungLoad-v1.html", "api": "api/index.html",
                 "model": "model.html"}  # the model page: MathJax, served by the site itself
SCREENSHOTS = Path(os.environ.get("SLUNGLOAD_SCREENSHOTS", ROOT / "outputs" / "docs-screenshots"))


def _chromium() -> str:
    """Chromium's path; a failure in CI without it, else a skip (and tornado, which _cdp needs)."""
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        if IN_CI:
            pytest.fail("CI must install Chromium (scripts/test.sh: apt-get install -y chromium)")
        pytest.skip("no chromium on PATH (apt-get install chromium); CI installs it and runs this test")
    _require("tornado")
    return chromium


def test_browser_loads_pages_with_images_and_no_console_error(site, tmp_path):
    chromium = _chromium()
    from _cdp import open_pages

    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    urls = {name: (site / path).resolve().as_uri() for name, path in BROWSER_PAGES.items()}
    report = open_pages(chromium, urls, SCREENSHOTS, tmp_path / "profile")
    (SCREENSHOTS / "report.json").write_text(json.dumps(report, indent=1))
    for name, page in report.items():
        assert page["loaded"], (name, page)
        assert page["images"] >= (1 if name in ("home", "env") else 0), (name, page)
        assert page["typeset"] >= page["math"], (name, page)  # every formula rendered
        assert not page["broken_images"], (name, page["broken_images"])
        assert not page["errors"], (name, page["errors"])
        assert (SCREENSHOTS / f"{name}.png").stat().st_size > 10_000
    assert report["model"]["math"] > 20


def test_browser_check_reports_a_broken_page(tmp_path):
    """The browser check can fail: a page with a missing image and a console error is reported."""
    chromium = _chromium()
    from _cdp import open_pages

    bad = tmp_path / "bad.html"
    bad.write_text("<html><body><img src='missing.png'><script>console.error('boom')</script></body></html>")
    report = open_pages(chromium, {"bad": bad.as_uri()}, tmp_path, tmp_path / "profile")["bad"]
    assert report["loaded"] and report["images"] == 1
    assert len(report["broken_images"]) == 1
    assert any("boom" in e for e in report["errors"]), report["errors"]
