"""The README and the documentation site (docs/, mkdocs.yml): links that hold, a CLI reference
that covers every flag, the version in `uvms --version` and in every manifest.

Fast (no compilation, no simulation) and without mkdocs, except the one test that builds
the site (skipped, with the reason, where mkdocs is not installed or .ci/run built it).

* Every link of the README and of every page under docs/ (markdown links and images, outside
  code) goes to a file that exists, and a `#anchor` to a heading of that file, under both
  GitHub's and MkDocs' heading anchors; a page's links stay inside docs/ or go to a notebook
  (the site has nothing else). The tutorials are the notebooks: a page's link to
  ../../notebooks/NAME.ipynb is one to the site's tutorials/NAME.ipynb
  (docs/_hooks/mkdocs_hooks.py).
* Every `docs/...` path that the code (uvms_jax/, tuning/, sweeps/), the docs, the notebooks
  or the README name exists, with its `#anchor`; and so does every path into the
  repository's other folders that the README or the docs name.
* The CLI reference page (reference/cli.md, made at every build by
  docs/_hooks/cli_reference.py in place of the placeholder docs/reference/cli.md) has every
  option string of every command in that command's section; its anchors are the page's.
"""

from __future__ import annotations

import argparse
import functools
import importlib.util
import json
import os
import re
import subprocess
import sys
import unicodedata
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
README = ROOT / "README.md"
CODE_DIRS = ("uvms_jax", "tuning", "sweeps")
REPO_DIRS = ("docs", "uvms_jax", "tuning", "sweeps", "tests", "benchmarks", "notebooks")
README_MAX_LINES = 250


@functools.lru_cache(maxsize=None)
def _cli_reference():
    spec = importlib.util.spec_from_file_location("uvms_cli_reference", DOCS / "_hooks" / "cli_reference.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


# --- markdown: headings, anchors, links --------------------------------------------------

FENCE = re.compile(r"^(```|~~~)")


def prose(text: str) -> str:
    """`text` without its fenced code blocks (their lines kept, emptied: line numbers hold)."""
    out, fence = [], False
    for line in text.split("\n"):
        if FENCE.match(line.lstrip()):
            fence = not fence
            out.append("")
            continue
        out.append("" if fence else line)
    return "\n".join(out)


def _heading_text(title: str) -> str:
    """A heading's text as rendered: links by their text, no code marks or emphasis."""
    title = re.sub(r"\s+#+\s*$", "", title.strip())               # closing hashes
    title = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", title)
    return title.replace("`", "").replace("*", "")


def slug_github(title: str) -> str:
    """The anchor GitHub gives a heading."""
    return re.sub(r"[^\w\- ]", "", _heading_text(title).lower()).replace(" ", "-")


def slug_mkdocs(title: str) -> str:
    """The anchor MkDocs gives a heading (Python-Markdown's toc slugify, the default)."""
    value = unicodedata.normalize("NFKD", _heading_text(title)).encode("ascii", "ignore").decode("ascii")
    value = re.sub(r"[^\w\s-]", "", value).strip().lower()
    return re.sub(r"[-\s]+", "-", value)


CLI_PAGE = DOCS / "reference" / "cli.md"      # a placeholder: the site's build makes the page


@functools.lru_cache(maxsize=None)
def cli_page() -> str:
    return _cli_reference().page()


def headings(path: Path, text: str | None = None) -> list:
    """The headings' titles of a markdown file (outside code; its `text` if given) or of a
    notebook's markdown cells."""
    if text is not None:
        pass
    elif path == CLI_PAGE:
        text = cli_page()
    elif path.suffix == ".ipynb":
        cells = json.loads(path.read_text())["cells"]
        text = "\n".join("".join(c["source"]) for c in cells if c["cell_type"] == "markdown")
    else:
        text = path.read_text()
    return [m.group(2) for m in re.finditer(r"^(#{1,6})\s+(.+)$", prose(text), flags=re.M)]


def anchors(path: Path, text: str | None = None) -> tuple:
    """({GitHub anchors}, {MkDocs anchors}) of a file's headings."""
    titles = headings(path, text)
    return {slug_github(t) for t in titles}, {slug_mkdocs(t) for t in titles}


def real_path(path: Path) -> Path:
    """A site path as a file of the repository: docs/tutorials/NAME.ipynb is notebooks/NAME.ipynb."""
    try:
        rel = path.resolve().relative_to((DOCS / "tutorials").resolve())
    except ValueError:
        return path
    return ROOT / "notebooks" / rel if rel.suffix == ".ipynb" else path


LINK = re.compile(r"!?\[(?:[^\]\[]|\[[^\]]*\])*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")


def links(text: str) -> list:
    """[(line number, target)] of the markdown links and images of a text, outside code."""
    out = []
    for i, line in enumerate(prose(text).split("\n"), 1):
        line = re.sub(r"`[^`]*`", "", line)                      # inline code
        out += [(i, m.group(1)) for m in LINK.finditer(line)]
    return out


def markdown_files() -> list:
    return [README] + sorted(p for p in DOCS.rglob("*.md") if "_hooks" not in p.parts)


def check_anchor(target: Path, anchor: str, where: str, text: str | None = None) -> None:
    assert target.suffix in (".md", ".ipynb"), f"{where}: #{anchor} into {target.name}, which has no headings"
    github, mkdocs = anchors(target, text)
    assert anchor in github and anchor in mkdocs, (
        f"{where}: #{anchor} is not a heading of {target.relative_to(ROOT)} "
        f"(GitHub's: {sorted(github)}; MkDocs': {sorted(mkdocs)})")


def dead_links(path: Path, text: str | None = None) -> list:
    """The dead links of one markdown file (its `text`, default: as on disk), as messages."""
    out = []
    text = path.read_text() if text is None else text
    for line, target in links(text):
        where = f"{path.relative_to(ROOT)}:{line}: ({target})"
        if re.match(r"^[a-z][a-z0-9+.-]*:", target):              # http:, https:, mailto:
            continue
        file, _, anchor = target.partition("#")
        if not file:                                        # an anchor of the page itself
            try:
                check_anchor(path, anchor, where, text)
            except AssertionError as e:
                out.append(str(e))
            continue
        dest = (path.parent / file).resolve()
        notebook = dest.suffix == ".ipynb" and dest.parent == (ROOT / "notebooks").resolve()
        if path != README and DOCS.resolve() not in (dest, *dest.parents) and not notebook:
            out.append(f"{where}: leaves docs/ (the site has only docs/ and the notebooks)")
            continue
        dest = real_path(dest)
        if not dest.exists():
            out.append(f"{where}: no such file")
            continue
        if anchor:
            try:
                check_anchor(dest, anchor, where)
            except AssertionError as e:
                out.append(str(e))
    return out


def test_links_hold():
    """Every link of the README and the docs: the file exists, the #anchor is a heading."""
    dead = [msg for f in markdown_files() for msg in dead_links(f)]
    assert not dead, "dead links:\n" + "\n".join(dead)


def test_link_checker_finds_dead_links():
    """The checker itself: a missing file, a missing anchor, a link out of docs/ are dead;
    code spans and fenced blocks are not links."""
    page = DOCS / "howto" / "_probe_not_a_page.md"
    text = ("# Probe\n\n[ok](../formats.md#gains) [ok](#probe) [nb](../../notebooks/quickstart.ipynb)\n"
            "[cli](../reference/cli.md#uvms-tune)\n"
            "[gone](no_such_page.md) [bad anchor](../formats.md#no-such-heading) [out](../../README.md)\n"
            "`[not a link](nowhere.md)`\n```\n[not a link](nowhere.md)\n```\n")
    msgs = dead_links(page, text)
    assert len(msgs) == 3, msgs
    assert "no such file" in msgs[0] and "no-such-heading" in msgs[1] and "leaves docs/" in msgs[2]


def test_slugs_of_github_and_mkdocs():
    assert slug_github("Tuners on the clock") == slug_mkdocs("Tuners on the clock") == "tuners-on-the-clock"
    assert slug_github("`uvms tune`: flags") == slug_mkdocs("`uvms tune`: flags") == "uvms-tune-flags"
    assert slug_github("Plant throughput: uvms bench") == "plant-throughput-uvms-bench"
    assert slug_mkdocs("Scale of J8, and the other preset") == "scale-of-j8-and-the-other-preset"
    assert slug_github("S1–S3 files") == "s1s3-files" and slug_mkdocs("S1–S3 files") == "s1s3-files"


PATH = re.compile(rf"(?<![\w/.$~-])((?:{'|'.join(REPO_DIRS)})/[\w./*-]*[\w/*])(?:#([\w-]+))?")


def named_paths(text: str, dirs=("docs",)) -> list:
    """[(path, anchor)] of the repository paths a text names (prose, code or comments)."""
    return [(p, a) for p, a in PATH.findall(text) if p.split("/")[0] in dirs]


def dead_paths(path: Path, text: str, dirs=("docs",)) -> list:
    out = []
    for p, anchor in named_paths(text, dirs):
        where = f"{path.relative_to(ROOT)}: {p}" + (f"#{anchor}" if anchor else "")
        if "runs" in p.split("/"):                 # outputs of a run (runs/ is not in the repository)
            continue
        if "*" in p:
            if not list(ROOT.glob(p)):
                out.append(f"{where}: matches no file")
            continue
        dest = real_path(ROOT / p)
        if not dest.exists():
            out.append(f"{where}: no such file")
        elif anchor:
            try:
                check_anchor(dest, anchor, where)
            except AssertionError as e:
                out.append(str(e))
    return out


def _code_files():
    for d in CODE_DIRS:
        yield from sorted((ROOT / d).rglob("*.py"))
        yield from sorted((ROOT / d).rglob("*.toml"))


def test_docs_paths_named_by_the_code_exist():
    """Every docs/... path (with its #anchor) that uvms_jax/, tuning/ or sweeps/ name: in
    --help texts, error messages, docstrings and comments."""
    dead = [m for f in _code_files() for m in dead_paths(f, f.read_text())]
    assert not dead, "\n".join(dead)


def test_paths_named_by_the_docs_and_the_readme_exist():
    """Every repository path (docs/, uvms_jax/, sweeps/, tuning/, tests/, benchmarks/,
    notebooks/) that the README, a page, an example file or a notebook names."""
    dead = []
    for f in markdown_files():
        dead += dead_paths(f, f.read_text(), REPO_DIRS)
    for f in sorted(DOCS.rglob("*")):
        if f.suffix in (".toml", ".py") and "_hooks" not in f.parts:
            dead += dead_paths(f, f.read_text())
    for nb in sorted((ROOT / "notebooks").glob("*.ipynb")):
        cells = json.loads(nb.read_text())["cells"]
        dead += dead_paths(nb, "\n".join("".join(c["source"]) for c in cells))
    assert not dead, "\n".join(dead)


def test_readme_sections_named_elsewhere_exist():
    """"README's *Set-up*", "README, *Python API*" (the notebooks) name headings the README has."""
    titles = [_heading_text(t) for t in headings(README)]
    texts = {nb: "\n".join("".join(c["source"]) for c in json.loads(nb.read_text())["cells"])
             for nb in sorted((ROOT / "notebooks").glob("*.ipynb"))}
    texts.update({f: f.read_text() for f in markdown_files() if f != README})
    missing = []
    for f, text in texts.items():
        for name in re.findall(r"README(?:'s|,)\s+\*([^*]+)\*", text):
            if not any(t.startswith(name) for t in titles):
                missing.append(f"{f.relative_to(ROOT)}: README section *{name}*")
    assert not missing, missing


# --- the site's pages and nav ------------------------------------------------------------

def test_every_page_is_in_the_nav():
    """Every page the nav of mkdocs.yml lists exists (the tutorials: a notebook of notebooks/;
    reference/cli.md: made by the build), and every page under docs/ is in it: listed, or in
    a folder whose pages the hook adds to their section (docs/_hooks/mkdocs_hooks.py, SECTIONS)."""
    hook = (DOCS / "_hooks" / "mkdocs_hooks.py").read_text()
    auto = {d for d in ("tutorials", "howto", "explanation", "reference") if f'"{d}":' in hook}
    assert len(auto) == 4, "the hook's SECTIONS changed: update this test"
    nav = (ROOT / "mkdocs.yml").read_text().split("\nnav:", 1)[1]
    listed = re.findall(r"^\s*-\s+(?:(?:\"[^\"]*\"|'[^']*'|[^:\n]+):\s+)?([\w./-]+\.(?:md|ipynb))\s*$", nav, flags=re.M)
    for uri in listed:
        assert real_path(DOCS / uri).is_file(), uri
    assert CLI_PAGE.relative_to(DOCS).as_posix() in listed
    pages = [p.relative_to(DOCS).as_posix() for p in markdown_files()[1:]]
    missing = [p for p in pages if p not in listed and p.split("/")[0] not in auto]
    assert not missing, f"pages missing from the nav of mkdocs.yml: {missing}"


def test_readme_is_short_and_keeps_the_set_up():
    text = README.read_text()
    assert len(text.splitlines()) <= README_MAX_LINES
    assert "## Set-up (two commands on a fresh machine)" in text and "UVMS_SLOW_TESTS=1" in text
    assert "pip install . && uvms table --out runs/table" in text
    ci = (ROOT / ".ci" / "run").read_text()
    # the README's test command is CI's, less CI's own reporting flags
    readme_cmd = re.search(r"pip install '\.\[test\]' && (python -m pytest [^\n]+)", text).group(1)
    for flag in readme_cmd.split()[3:]:
        assert flag in ci, flag


# --- the CLI reference --------------------------------------------------------------------

def _sections(text: str) -> dict:
    """{title: body} of the level-2 sections of a page."""
    out = {}
    for part in re.split(r"^## ", text, flags=re.M)[1:]:
        title, _, body = part.partition("\n")
        out[title.strip()] = body
    return out


def test_cli_reference_covers_every_flag_of_every_command():
    from sweeps import commands
    ref = _cli_reference()
    sections = _sections(cli_page())
    tree = ref.subcommands(ref.build_parser())
    names = [name for name, _, _ in tree]
    assert {f"uvms {c}" for c in commands.REGISTRY} <= set(names)
    missing = []
    for name, parser, _ in tree:
        body = sections.get(name)
        if body is None:
            missing.append(f"no section '## {name}'")
            continue
        for opt in ref.option_strings(parser):
            if not re.search(rf"(?<![\w-]){re.escape(opt)}(?![\w-])", body):
                missing.append(f"{name}: {opt}")
    assert not missing, "missing from the CLI reference (docs/_hooks/cli_reference.py):\n" + "\n".join(missing)
    # the coverage check sees every action: a flag added to a command is a flag it looks for
    sim = dict((n, p) for n, p, _ in tree)["uvms simulate"]
    assert "--out" in ref.option_strings(sim) and "--control-dt" in ref.option_strings(sim)


# --- the version ---------------------------------------------------------------------------

def test_version_flag(capsys):
    import uvms_jax
    from importlib import metadata
    from sweeps.cli import main
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == uvms_jax.__version__
    project = re.search(r'^version = "([^"]+)"', (ROOT / "pyproject.toml").read_text(), flags=re.M).group(1)
    assert uvms_jax.__version__ == project
    try:
        assert metadata.version("uvms-jax") == project
    except metadata.PackageNotFoundError:      # run from a checkout that is not installed
        pass


def test_every_manifest_has_the_version(tmp_path):
    """output.write_manifest (bench, identify, tune's report) and run_info, which every
    store manifest (simulate, table, sweep, montecarlo, tune) includes."""
    import uvms_jax
    from sweeps.output import run_info, write_manifest
    from sweeps.store import Store
    args = argparse.Namespace(out=str(tmp_path), quiet=True)
    write_manifest(tmp_path, args)
    assert json.loads((tmp_path / "manifest.json").read_text())["version"] == uvms_jax.__version__
    assert run_info(args)["version"] == uvms_jax.__version__
    with Store.open(tmp_path / "store", "sweep", {"a": 1}) as store:
        store.write_manifest({**run_info(args)})
    assert json.loads((tmp_path / "store" / "manifest.json").read_text())["version"] == uvms_jax.__version__


# --- the site builds ------------------------------------------------------------------------

def test_mkdocs_build_strict(tmp_path):
    """`mkdocs build --strict`: no warning (dead links or anchors, pages outside the nav,
    docstrings mkdocstrings cannot read, a stale CLI page)."""
    if importlib.util.find_spec("mkdocs") is None:
        pytest.skip("mkdocs is not installed (pip install -e '.[docs]'); .ci/run builds the site")
    if os.environ.get("UVMS_DOCS_BUILT") == "1":
        pytest.skip(".ci/run builds the site with --strict beside the tests (UVMS_DOCS_BUILT=1)")
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    r = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "site")],
                       cwd=ROOT, capture_output=True, text=True, timeout=300, env=env)
    assert r.returncode == 0, r.stderr[-4000:]
    assert not re.search(r"^(WARNING|ERROR)\b", r.stderr, flags=re.M), r.stderr[-4000:]


# --- the commands the README and the docs show ----------------------------------------------

def shown_commands(text: str) -> list:
    """[(line number, argv)] of the `uvms ...` command lines in a page's code (indented or
    fenced blocks, continuation lines joined; lines with a placeholder `...` left out)."""
    import shlex
    out, lines, fence = [], text.split("\n"), False
    i = 0
    while i < len(lines):
        if FENCE.match(lines[i].lstrip()):
            fence = not fence
        code = fence or lines[i].startswith("    ")
        start, line = i, lines[i].strip()
        while line.endswith("\\") and i + 1 < len(lines):
            i += 1
            line = line[:-1] + " " + lines[i].strip()
        i += 1
        line = line.split(" #", 1)[0].strip()                  # a trailing comment
        listing = re.search(r"\S\s{2,}[a-z(]", line)            # "uvms table    the paper's ..."
        if code and line.startswith("uvms ") and not listing and "..." not in line and "|" not in line:
            out.append((start + 1, shlex.split(line)[1:]))
    return out


def test_commands_shown_in_the_readme_and_the_docs_parse():
    """Every `uvms ...` line of the README and the pages is accepted by the parser (its flags
    and values exist: a renamed or removed flag fails here, not in a reader's shell)."""
    from sweeps.cli import build_parser
    from sweeps.errors import UsageError
    parser = build_parser()
    bad, n = [], 0
    for f in markdown_files():
        for line, argv in shown_commands(f.read_text()):
            if "--help" in argv or any(re.fullmatch(r"[A-Z_]{3,}", a) for a in argv):    # uvms COMMAND --help
                continue
            n += 1
            try:
                parser.parse_args(argv)
            except (UsageError, SystemExit) as e:
                bad.append(f"{f.relative_to(ROOT)}:{line}: uvms {' '.join(argv)}: {e}")
    assert n > 30 and not bad, "\n".join(bad)
