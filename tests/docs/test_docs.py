"""The docs: the README's two commands, the Sphinx site (built with -W), docstrings of every
public name, docs that stand on their own, and the built site in a headless browser."""

from __future__ import annotations

import contextlib
import importlib
import inspect
import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
# one worker builds the site once (built_site is a session fixture of that worker)
pytestmark = pytest.mark.xdist_group("docs_site")


def _readme_commands() -> list[str]:
    readme = (ROOT / "README.md").read_text()
    blocks = readme.split("```bash")[1:]
    return [
        line.strip()
        for block in blocks
        for line in block.split("```")[0].splitlines()
        if line.strip() and not line.strip().startswith("#")
    ]


def test_readme_has_the_two_fresh_machine_commands_and_ci_runs_the_second():
    commands = _readme_commands()
    assert len(commands) == 2
    install_and_run, install_and_test = commands
    assert install_and_run.startswith("python -m pip install ")
    assert "torchdrcpi fit mountain_car --plot " in install_and_run
    assert install_and_test.startswith("python -m pip install ")
    assert install_and_test.endswith("python -m pytest")
    ci = (ROOT / ".ci" / "run").read_text()
    # .ci/run runs the second command as it stands (followed only by "|| exit $?")
    assert any(line.strip().startswith(install_and_test) for line in ci.splitlines())
    # every extra the two commands name exists in pyproject
    pyproject = (ROOT / "pyproject.toml").read_text()
    for extras in re.findall(r"\.\[([a-z,]+)\]", install_and_test):
        for extra in extras.split(","):
            assert re.search(rf"^{extra} = \[", pyproject, re.M), extra


@pytest.mark.slow
def test_readme_first_command_runs(tmp_path):
    """The first command after its install step (the install is what CI's own does)."""
    command = _readme_commands()[0].split("&&", 1)[1].strip()
    argv = shlex.split(command)
    assert argv[0] == "torchdrcpi"
    exe = shutil.which("torchdrcpi")
    argv = [exe, *argv[1:]] if exe else [sys.executable, "-m", "torchdrcpi", *argv[1:]]
    env = {**os.environ, "MPLBACKEND": "Agg", "PYTHONPATH": str(ROOT)}
    out = subprocess.run(argv, cwd=tmp_path, capture_output=True, text=True, env=env, timeout=600)
    assert out.returncode == 0, out.stderr
    assert out.stdout.count("DRCPI on mountain_car") == 1  # one summary
    # with the noise and without it, one line each
    assert out.stdout.count("final policy on") == 2 and "noise-free" in out.stdout
    png = tmp_path / argv[argv.index("--plot") + 1]
    assert png.stat().st_size > 10_000


def test_docs_stand_on_their_own():
    """No references to documents outside the repository (the spec, shared/)."""
    paths = [ROOT / "README.md", *(ROOT / "docs").glob("*.md"), *(ROOT / "notebooks").glob("*")]
    paths += list((ROOT / "torchdrcpi").rglob("*.py"))
    for path in paths:
        text = path.read_text(encoding="utf-8")
        assert "SPEC" not in text, path
        assert "shared/" not in text, path


PUBLIC_MODULES = [
    "torchdrcpi",
    "torchdrcpi.domains",
    "torchdrcpi.domains.base",
    "torchdrcpi.domains.pendulum",
    "torchdrcpi.domains.mountain_car",
    "torchdrcpi.domains.acrobot",
    "torchdrcpi.domains.cartpole",
    "torchdrcpi.domains.gym_ids",
    "torchdrcpi.dominance",
    "torchdrcpi.policies",
    "torchdrcpi.boundary",
    "torchdrcpi.rollouts",
    "torchdrcpi.evaluation",
    "torchdrcpi.episodes",
    "torchdrcpi.algorithms",
    "torchdrcpi.api",
    "torchdrcpi.experiments",
    "torchdrcpi.plotting",
    "torchdrcpi.threads",
    "torchdrcpi.gym",
    "torchdrcpi.cli",
]


def _public_names(module) -> list[str]:
    names = getattr(module, "__all__", None)
    if names is None:
        names = [
            n
            for n, v in vars(module).items()
            if not n.startswith("_")
            and getattr(v, "__module__", None) == module.__name__
            and (inspect.isfunction(v) or inspect.isclass(v))
        ]
    return list(names)


def _check_function(qualname: str, fn, problems: list[str]) -> None:
    from numpydoc.docscrape import FunctionDoc

    if not inspect.getdoc(fn):
        problems.append(f"{qualname}: no docstring")
        return
    sig = inspect.signature(fn)
    doc = FunctionDoc(fn)
    documented = set()
    for section in ("Parameters", "Other Parameters"):
        for p in doc[section]:
            documented |= {n.strip().lstrip("*") for n in p.name.split(",")}
    params = [p.name for p in sig.parameters.values() if p.name not in ("self", "cls")]
    missing = [p for p in params if p not in documented]
    if missing:
        problems.append(f"{qualname}: Parameters lacks {missing}")
    ret = sig.return_annotation
    if ret not in (None, "None", inspect.Signature.empty) and not (doc["Returns"] or doc["Yields"]):
        problems.append(f"{qualname}: no Returns section")


def test_every_public_name_has_numpy_style_parameters_and_returns():
    """Every public function and method (torchdrcpi.svm aside: it is being rewritten) documents
    each parameter, and its return value unless it returns None."""
    pytest.importorskip("numpydoc")
    problems: list[str] = []
    for name in PUBLIC_MODULES:
        module = importlib.import_module(name)
        for n in _public_names(module):
            obj = getattr(module, n)
            if getattr(obj, "__module__", "").startswith("torchdrcpi.svm"):
                continue
            if inspect.isfunction(obj):
                _check_function(f"{name}.{n}", obj, problems)
            elif inspect.isclass(obj):
                if not inspect.getdoc(obj):
                    problems.append(f"{name}.{n}: no docstring")
                for k, member in vars(obj).items():
                    # private names are skipped, except the protocol's _transition on Domain
                    if k.startswith("_") and not (k == "_transition" and n == "Domain"):
                        continue
                    if isinstance(member, (staticmethod, classmethod)):
                        member = member.__func__
                    if inspect.isfunction(member):
                        _check_function(f"{name}.{n}.{k}", member, problems)
                    elif isinstance(member, property) and not inspect.getdoc(member):
                        problems.append(f"{name}.{n}.{k}: no docstring")
    assert not sorted(set(problems)), "\n".join(sorted(set(problems)))


@pytest.fixture(scope="session")
def built_site(tmp_path_factory) -> Path:
    """The site, built once with warnings as errors, notebooks rendered from their outputs."""
    pytest.importorskip("sphinx")
    pytest.importorskip("myst_nb")
    out = tmp_path_factory.mktemp("site") / "html"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    env.pop("TORCHDRCPI_DOCS_EXECUTE", None)
    cmd = [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html"]
    run = subprocess.run(
        [*cmd, str(ROOT / "docs"), str(out), "-d", str(out.parent / "doctrees")],
        capture_output=True,
        text=True,
        env=env,
        timeout=900,
    )
    assert run.returncode == 0, run.stdout[-4000:] + run.stderr[-8000:]
    return out


@pytest.mark.slow
def test_site_builds_warning_free_with_api_and_tutorials(built_site):
    api = (built_site / "api" / "torchdrcpi.html").read_text()
    assert 'id="torchdrcpi.fit"' in api
    assert (
        'id="torchdrcpi.domains.base.check_common_params"'
        in (built_site / "api" / "domains.html").read_text()
    )
    for page in ("getting_started", "custom_domains", "gymnasium", "results", "citing"):
        assert (built_site / f"{page}.html").exists(), page
    tutorials = sorted((built_site / "tutorials").glob("*.html"))
    assert len(tutorials) == len(list((ROOT / "notebooks").glob("*.ipynb")))
    for page in tutorials:
        html = page.read_text()
        assert "<img" in html, f"{page.name} shows no figure: commit the notebook with outputs"


CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]


# Tables and code blocks whose box reaches past the right edge of the article column.
OVERFLOW_JS = """() => {
  const article = document.querySelector('.bd-article') || document.querySelector('main');
  if (!article) return [];
  const right = article.getBoundingClientRect().right + 1;
  return [...article.querySelectorAll('table, pre')]
    .filter(e => e.getBoundingClientRect().right > right)
    .map(e => e.tagName + ' ' + (e.textContent || '').trim().slice(0, 40));
}"""


def _chromium() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


@contextlib.contextmanager
def _served(built_site):
    """The built site on a local HTTP server, and playwright's sync API with the system
    Chromium (the test skips where either is missing; nothing is downloaded)."""
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed")
    chromium = _chromium()
    if chromium is None:
        pytest.skip("no system Chromium (apt-get install -y chromium); not downloading one")
    import functools
    import http.server
    import threading

    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *args):  # no request log on stderr
            pass

    handler = functools.partial(Quiet, directory=str(built_site))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        with sync_api.sync_playwright() as p:
            browser = p.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS)
            try:
                yield browser, f"http://127.0.0.1:{server.server_address[1]}"
            finally:
                browser.close()
    finally:
        server.shutdown()
        server.server_close()  # the listening socket too (an open one warns, an error here)
        thread.join(timeout=10)


# The article column's width, and the right edge of the last header cell of the first
# table with a header cell of the given text (typographic apostrophes read as '), the
# heights of that cell and of a body cell (None: no such table).
WIDTHS_JS = """(header) => {
  const article = document.querySelector('.bd-article-container');
  const table = [...document.querySelectorAll('.bd-article table')]
    .find(t => [...t.querySelectorAll('th')].some(
      th => th.textContent.trim().replace(/\u2019/g, "'") === header));
  const last = table ? [...table.querySelectorAll('thead th')].pop() : null;
  return {
    article: article ? article.getBoundingClientRect().width : 0,
    lastRight: last ? last.getBoundingClientRect().right : null,
    lastHeight: last ? last.getBoundingClientRect().height : null,
    cellHeight: table ? table.querySelector('tbody td').getBoundingClientRect().height : null,
  };
}"""


@pytest.mark.slow
def test_wide_pages_use_the_width_of_a_wide_window(built_site, tmp_path):
    """At 1400 px the article is over 1000 px wide and the wide tables' last columns are
    on screen, each row on one line; the navbar follows a reader's way through the docs."""
    with _served(built_site) as (browser, base):
        page = browser.new_page(viewport={"width": 1400, "height": 900})
        for rel, header in (("results.html", "Time (s)"), ("gymnasium.html", "wall time / DQN's")):
            page.goto(f"{base}/{rel}")
            page.wait_for_load_state("load")
            page.screenshot(path=str(tmp_path / rel.replace(".html", ".png")), full_page=False)
            got = page.evaluate(WIDTHS_JS, header)
            assert got["article"] > 1000, f"{rel}: the article is {got['article']:.0f} px wide"
            assert got["lastRight"] is not None, f"{rel}: no table with a {header!r} column"
            assert got["lastRight"] <= 1400, f"{rel}: {header!r} ends at {got['lastRight']} px"
            # a number or a name does not wrap: a body row is one line high
            assert got["cellHeight"] < 2 * 24, f"{rel}: a row of {got['cellHeight']} px"
        page.goto(f"{base}/index.html")
        navbar = page.eval_on_selector_all(
            ".bd-header .bd-navbar-elements .nav-link",
            "els => els.map(e => e.textContent.trim()).filter(t => t)",
        )
        assert navbar[:6] == [
            "Getting started",
            "Tutorials",
            "User guide",
            "gymnasium",
            "API reference",
            "Results",
        ], navbar
        assert "The acrobot: why its defaults differ from the paper" not in navbar[:6]


@pytest.mark.slow
def test_site_in_a_headless_browser(built_site):
    """Index, API anchor, a tutorial's images, search, console errors, internal links."""
    errors: list[str] = []
    with _served(built_site) as (browser, base):
        page = browser.new_page()
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.on(
            "response",
            lambda r: errors.append(f"HTTP {r.status} {r.url}") if r.status >= 400 else None,
        )

        page.goto(f"{base}/index.html")
        assert "torchdrcpi" in page.title()
        page.goto(f"{base}/api/torchdrcpi.html")
        assert page.locator('[id="torchdrcpi.fit"]').count() == 1

        page.goto(f"{base}/tutorials/quickstart.html")
        page.wait_for_load_state("load")
        images = page.locator("img")
        assert images.count() >= 1
        widths = page.eval_on_selector_all(
            "img", "els => els.map(e => e.complete ? e.naturalWidth : 0)"
        )
        assert widths and all(w > 0 for w in widths), widths

        page.goto(f"{base}/search.html?q=fit")
        page.wait_for_selector("#search-results li", timeout=30_000)
        assert page.locator("#search-results li").count() >= 1

        # every internal link of every page resolves
        broken = []
        pages = [
            p
            for p in sorted(built_site.rglob("*.html"))
            if not p.relative_to(built_site).parts[0].startswith("_")  # theme templates
        ]
        assert len(pages) > 20
        for html in pages:
            rel = html.relative_to(built_site).as_posix()
            # the links are in the DOM once it is parsed: no need to wait for images
            page.goto(f"{base}/{rel}", wait_until="domcontentloaded")
            hrefs = page.eval_on_selector_all("a[href]", "els => els.map(e => e.href)")
            for href in set(hrefs):
                if not href.startswith(base):
                    continue
                target = href.split("#")[0].split("?")[0][len(base) + 1 :] or "index.html"
                path = built_site / target
                if path.is_dir():
                    path = path / "index.html"
                if not path.exists():
                    broken.append(f"{rel} -> {href}")
        assert not broken, broken

        # every top-level page has a sidebar with links; no table or code block is
        # wider than its column (they scroll inside it instead of being cut off)
        index = (built_site / "index.html").read_text()
        top = sorted(set(re.findall(r'class="reference internal" href="([a-z_]+\.html)"', index)))
        assert {"getting_started.html", "results.html"} <= set(top), top
        empty, overflowing = [], []
        for rel in top:
            page.goto(f"{base}/{rel}")
            links = page.locator(".bd-sidebar-primary nav.bd-links a").count()
            if links == 0:
                empty.append(rel)
        for html in pages:
            rel = html.relative_to(built_site).as_posix()
            page.goto(f"{base}/{rel}")
            wide = page.evaluate(OVERFLOW_JS)
            overflowing += [f"{rel}: {w}" for w in wide]
        assert not empty, f"pages with an empty sidebar: {empty}"
        assert not overflowing, overflowing
    assert not errors, errors


def test_notebooks_are_committed_with_their_outputs():
    """Figures visible on GitHub: every code cell ran, no errors, every notebook has a figure."""
    nbformat = pytest.importorskip("nbformat")
    notebooks = sorted((ROOT / "notebooks").glob("*.ipynb"))
    assert len(notebooks) >= 6
    linked = {p.name for p in (ROOT / "docs" / "tutorials").glob("*.ipynb")}
    assert linked == {p.name for p in notebooks}, "link every notebook into docs/tutorials/"
    for path in notebooks:
        nb = nbformat.read(path, as_version=4)
        code = [c for c in nb.cells if c.cell_type == "code"]
        assert all(c.get("execution_count") for c in code), f"{path.name}: unexecuted cells"
        outputs = [o for c in code for o in c.get("outputs", [])]
        assert not [o for o in outputs if o.get("output_type") == "error"], path.name
        assert any("image/png" in o.get("data", {}) for o in outputs), f"{path.name}: no figure"
