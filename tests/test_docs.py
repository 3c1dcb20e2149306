"""The documentation: the README is short and current, every code block runs, the site builds.

The site is built with the command the README gives (``python -m sphinx -W --keep-going -b
html docs docs/_build/html``: warnings are errors); the build is incremental, so after
``.ci/run`` has built it this test only re-checks it. Its home page, an API page, an example
page and the search page are then opened in headless Chromium and their rendered DOM is read.
The build needs the ``docs`` extra; without it the site tests skip, saying why, except under
CI, where a missing extra is a failure.
"""

from __future__ import annotations

import ast
import contextlib
import importlib.util
import io
import os
import re
import shlex
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

import rbc
from tests.browser_utils import CHROMIUM, CHROMIUM_FLAGS

REPO = Path(__file__).resolve().parents[1]
README = REPO / "README.md"
DOCS = REPO / "docs"
SITE = DOCS / "_build" / "html"
PAGES = sorted(DOCS.glob("*.md"))
PACKAGES = ("rbc", "controllers", "estimators", "realtime", "viz", "robots", "urdf")

#: The README's Python blocks that tests/test_readme.py executes (the first ones).
README_BLOCKS_ELSEWHERE = 2

#: Largest README [bytes].
README_LIMIT = 12 * 1024

#: Languages of the fenced blocks that hold commands, not Python.
COMMAND_LANGUAGES = {"bash", "console"}

FENCE = re.compile(r"^```([^\n`]*)\n(.*?)^```", flags=re.S | re.M)


def run_in_repo(arguments: list[str], timeout: float) -> subprocess.CompletedProcess:
    """``python ARGUMENTS`` from the repository root, one BLAS thread, no display; exit 0."""
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg"}
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO), env.get("PYTHONPATH")]))
    result = subprocess.run(
        [sys.executable, *arguments],
        cwd=REPO,
        capture_output=True,
        text=True,
        env=env,
        timeout=timeout,
    )
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return result


def fenced_blocks(path: Path) -> list[tuple[str, str]]:
    """(language, text) of every fenced code block of a Markdown file."""
    return [
        (lang.split()[0] if lang.strip() else "", body)
        for lang, body in FENCE.findall(path.read_text())
    ]


def commands(text: str) -> list[list[str]]:
    """The command lines of a bash/console block, split into words (chained with &&)."""
    out = []
    for line in text.splitlines():
        line = line.split("  #", 1)[0].strip()
        line = line.removeprefix("$ ").strip()
        for part in line.split("&&"):
            if part.strip():
                out.append(shlex.split(part))
    return out


def test_readme_is_short_and_has_no_history():
    """≤ 12 KB, and no log of the work: no commit hashes, sessions, re-measurements, issues."""
    text = README.read_text()
    assert len(text.encode()) <= README_LIMIT
    for pattern in (
        r"\bsession",
        r"re-measured",
        r"\bissue \d",
        r"\b(?=[0-9a-f]*\d)[0-9a-f]{7,40}\b",
    ):
        assert not re.search(pattern, text, flags=re.I), pattern


def test_readme_keeps_the_two_quick_start_commands():
    """The Quick start's commands, exactly (CI runs the second as written)."""
    blocks = [body.strip() for lang, body in fenced_blocks(README)]
    assert "pip install -e . && python -m robots.prosthesis.run" in blocks
    assert 'pip install -e ".[test]" && python -m pytest -q' in blocks


@pytest.mark.parametrize("path", [README, *PAGES], ids=lambda p: p.name)
def test_code_blocks_are_commands_or_executed_python(path):
    """Every block is a bash/console command block, a text sample, or the README's Python."""
    for lang, _body in fenced_blocks(path):
        if lang == "python":
            continue  # executed: the README's by tests/test_readme.py and below, the pages' below
        assert lang in COMMAND_LANGUAGES | {"text", "{include}", "{toctree}", "{eval-rst}"}, (
            f"{path.name}: a ```{lang} block is neither a command nor executed"
        )


@pytest.mark.parametrize("path", [README, *PAGES], ids=lambda p: p.name)
def test_commands_name_modules_and_files_that_exist(path):
    """``python -m X`` names an importable module; ``python FILE`` a file of the project."""
    for lang, body in fenced_blocks(path):
        if lang not in COMMAND_LANGUAGES:
            continue
        for words in commands(body):
            while words and "=" in words[0]:  # environment assignments
                words = words[1:]
            if not words or words[0] != "python":
                continue
            if words[1] == "-m":
                assert importlib.util.find_spec(words[2]) is not None, words
            else:
                assert (REPO / words[1]).is_file(), words


@pytest.mark.parametrize(
    "path",
    [page for page in PAGES if any(lang == "python" for lang, _ in fenced_blocks(page))],
    ids=lambda p: p.name,
)
def test_python_blocks_of_the_pages_run(path, monkeypatch, capsys):
    """Every ```python block of a page runs as written, from the repository root."""
    monkeypatch.chdir(REPO)
    for lang, body in fenced_blocks(path):
        if lang == "python":
            exec(compile(body, f"{path.name} block", "exec"), {"__name__": "__docs__"})
    assert capsys.readouterr().out.strip(), f"{path.name}: the blocks print nothing"


#: Modules whose command lines the blocks may show without being the project's.
TOOLS = {"pytest", "sphinx", "pip"}


def help_text(module: str) -> str:
    """``python -m module --help``: its ``main(["--help"])`` in-process, else a subprocess."""
    target = importlib.import_module(module)
    if not hasattr(target, "main") and importlib.util.find_spec(module + ".__main__"):
        target = importlib.import_module(module + ".__main__")
    if hasattr(target, "main"):
        out = io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
            with pytest.raises(SystemExit) as exit_:
                target.main(["--help"])
        assert exit_.value.code in (0, None), module
        return out.getvalue()
    result = subprocess.run(
        [sys.executable, "-m", module, "--help"], capture_output=True, text=True, cwd=REPO
    )
    assert result.returncode == 0, result.stderr[-2000:]
    return result.stdout


def test_command_options_exist():
    """Every ``--option`` a block gives a project command is one its ``--help`` lists."""
    helps: dict[str, str] = {}
    for path in [README, *PAGES]:
        for lang, body in fenced_blocks(path):
            if lang not in COMMAND_LANGUAGES:
                continue
            for words in commands(body):
                if len(words) < 3 or words[:2] != ["python", "-m"] or words[2] in TOOLS:
                    continue
                module = words[2]
                if module not in helps:
                    helps[module] = help_text(module)
                for word in words[3:]:
                    if word.startswith("--"):
                        option = word.split("=", 1)[0]
                        assert re.search(rf"{option}\b", helps[module]), (path.name, module, option)
    assert {"robots.prosthesis.run", "app.track", "robots.prosthesis.realtime"} <= set(helps)


def test_readme_urdf_example_runs_and_learns(monkeypatch):
    """The README's other Python blocks execute from the project root; RMSE falls per trial."""
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    blocks = blocks[README_BLOCKS_ELSEWHERE:]
    assert blocks, "the README has no URDF example"
    monkeypatch.chdir(REPO)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        for block in blocks:
            exec(compile(block, "README.md", "exec"), {"__name__": "readme"})
    rows = [line.split(None, 1) for line in out.getvalue().splitlines()]
    assert [int(k) for k, _ in rows] == [1, 2, 3]
    rmse = np.array([[float(x) for x in re.findall(r"[-+0-9.e]+", r)] for _, r in rows])
    assert np.all(np.diff(rmse, axis=0) < 0)


def test_one_version():
    """``rbc.__version__`` is the version pyproject reads, and the one CITATION.cff cites."""
    pyproject = tomllib.loads((REPO / "pyproject.toml").read_text())
    assert "version" not in pyproject["project"]
    assert pyproject["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "rbc.__version__"}
    assert re.fullmatch(r"\d+\.\d+\.\d+", rbc.__version__)
    cff = (REPO / "CITATION.cff").read_text()
    assert re.search(r"^version: (\S+)$", cff, flags=re.M).group(1) == rbc.__version__
    assert f"## [{rbc.__version__}]" in (REPO / "CHANGELOG.md").read_text()


def test_packages_ship_py_typed():
    """Each package has a ``py.typed`` marker and the wheel's package-data includes it."""
    data = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]
    for package in PACKAGES:
        assert (REPO / package / "py.typed").is_file(), package
        assert "py.typed" in data["package-data"][package], package


def layer_table() -> dict[str, set[str]]:
    """``MAY_IMPORT`` of tests/test_architecture.py, read from its source (not imported)."""
    tree = ast.parse((REPO / "tests" / "test_architecture.py").read_text())
    for node in tree.body:
        target = getattr(node, "target", None) or (getattr(node, "targets", None) or [None])[0]
        if isinstance(target, ast.Name) and target.id == "MAY_IMPORT":
            return ast.literal_eval(node.value)
    raise AssertionError("tests/test_architecture.py has no MAY_IMPORT")


def test_architecture_page_states_the_layers_the_test_enforces():
    """The Architecture page's "may import" column is tests/test_architecture.py's table."""
    text = (DOCS / "architecture.md").read_text()
    stated = {}
    for row in re.findall(r"^\| `(\w+)` \|.*\| (.+) \|$", text, flags=re.M):
        package, may = row
        stated[package] = set(re.findall(r"`(\w+)`", may))
    assert stated == {package: set(may) for package, may in layer_table().items()}


def test_api_reference_lists_the_public_packages():
    """conf.py's one package list covers the documented layers."""
    tree = ast.parse((DOCS / "conf.py").read_text())
    listed = next(
        ast.literal_eval(node.value)
        for node in tree.body
        if isinstance(node, ast.Assign) and node.targets[0].id == "API_PACKAGES"
    )
    assert {"rbc", "controllers", "estimators", "realtime", "viz"} <= {n for n, _ in listed}


# --- the site -------------------------------------------------------------------------


def _need(module: str) -> None:
    if importlib.util.find_spec(module) is None:
        if os.environ.get("CI"):
            raise RuntimeError(f"CI must install the docs extra ({module}); see .ci/run")
        pytest.skip(f"{module} is not installed (pip install -e '.[docs]')")


@pytest.fixture(scope="module")
def site() -> Path:
    """The built site: the README's docs command, warnings as errors (incremental)."""
    for module in ("sphinx", "myst_parser", "sphinx_gallery", "furo"):
        _need(module)
    command = ["-m", "sphinx", "-W", "--keep-going", "-b", "html", "docs"]
    run_in_repo([*command, str(SITE.relative_to(REPO))], timeout=900)
    return SITE


def dom(page: Path, profile: Path, query: str = "") -> str:
    """The DOM of ``page`` after headless Chromium ran its scripts."""
    if not os.path.exists(CHROMIUM):
        if os.environ.get("CI"):
            raise RuntimeError(f"CI must provide {CHROMIUM}; see .ci/run")
        pytest.skip(f"{CHROMIUM} is absent (apt-get install chromium)")
    command = [
        CHROMIUM,
        *CHROMIUM_FLAGS,
        f"--user-data-dir={profile}",
        "--virtual-time-budget=10000",  # [virtual ms]: the search runs in timeouts
        "--dump-dom",
        page.resolve().as_uri() + query,
    ]
    result = subprocess.run(
        command,
        capture_output=True,
        text=True,
        timeout=90,
        env={**os.environ, "HOME": str(profile)},
    )
    assert result.returncode == 0, result.stderr[-2000:]
    return result.stdout


def test_home_page_renders_with_title_and_navigation(site, tmp_path):
    html = dom(site / "index.html", tmp_path)
    assert re.search(r"<title>rbc-prosthesis.*</title>", html)
    assert "What matters for hardware" in html
    navigation = re.search(r'<div class="sidebar-tree">(.*?)</div>', html, flags=re.S).group(1)
    for page in ("getting-started.html", "paper.html", "device.html", "walking.html"):
        assert f'href="{page}"' in navigation, page
    for page in ("realtime.html", "robots.html", "architecture.html", "benchmarks.html"):
        assert f'href="{page}"' in navigation, page
    assert 'href="api.html"' in navigation
    assert 'href="auto_examples/index.html"' in navigation


def test_api_page_renders_the_docstrings(site, tmp_path):
    html = dom(site / "api" / "rbc.model.html", tmp_path)
    assert re.search(r"<title>rbc\.model.*</title>", html)
    assert 'id="rbc.model.RobotModel"' in html
    assert 'id="rbc.model.RobotModel.from_urdf"' in html
    assert "Args" in html or "Parameters" in html


#: Each gallery page, and a line its run prints (the run's output is on the page; None:
#: a page another part of the docs owns, its figure checked only).
GALLERY_OUTPUT = {
    "plot_device_ekf": "EKF velocity RMS error",
    "plot_learning_while_walking": None,
    "plot_own_leg": "trial 3: RMSE hip",
    "plot_realtime_timing": "ticks run:",
    "plot_reproduce_paper": "trial 5: RMSE1/0.02 m",
    "plot_urdf_cli": "results written to",
    "plot_urdf_robot": "trial 3: RMSE [rad]",
}


def test_every_example_is_a_gallery_page():
    """Each ``examples/plot_*.py`` is checked below (a new one gets its line here)."""
    assert {p.stem for p in (REPO / "examples").glob("plot_*.py")} == set(GALLERY_OUTPUT)


@pytest.mark.parametrize("example", sorted(GALLERY_OUTPUT))
def test_example_page_shows_the_figure_its_run_made(site, tmp_path, example):
    from PIL import Image

    html = dom(site / "auto_examples" / f"{example}.html", tmp_path)
    images = re.findall(rf'<img[^>]+src="(\.\./_images/sphx_glr_{example}_\d+\.png)"', html)
    assert images, "no figure on the example page"
    for image_path in images:
        with Image.open((site / "auto_examples" / image_path).resolve()) as image:
            pixels = np.asarray(image.convert("L"), dtype=float)
        assert pixels.shape[0] > 200 and pixels.shape[1] > 300
        assert pixels.std() > 10.0  # a drawn figure, not a blank image
    printed = GALLERY_OUTPUT[example]
    assert printed is None or printed in html  # the run's printed output is on the page


def test_search_index_is_present_and_searches(site, tmp_path):
    index = (site / "searchindex.js").read_text()
    assert "RobotModel" in index and "RiccatiGain" in index and "RigidBodyEkf" in index
    html = dom(site / "search.html", tmp_path, "?q=RobotModel")
    results = re.search(r'<ul[^>]*class="search">(.*?)</ul>', html, flags=re.S)
    assert results, "the search page shows no results"
    assert 'href="api/rbc.model.html#rbc.model.RobotModel"' in results.group(1)


def test_realtime_example_script_runs_and_draws(tmp_path):
    """The linked (not built) real-time example runs the loop briefly and draws its timing."""
    script = ["examples/realtime_loop.py", "--duration", "0.5", "--out", str(tmp_path)]
    result = run_in_repo(script, timeout=300)
    assert re.search(r"exit status [01]; \d+ ticks", result.stdout)
    assert (tmp_path / "timing.png").stat().st_size > 10_000
    assert (tmp_path / "flight_log.parquet").is_file()


def test_home_page_and_readme_show_the_same_headline_table():
    """The results table is written twice (README, docs home page): the two agree."""

    def table(text: str) -> str:
        start = text.index("| setting | RMSE₁")
        return text[start : text.index("\n\n", start)]

    assert table(README.read_text()) == table((DOCS / "index.md").read_text())
