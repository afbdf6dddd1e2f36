"""MkDocs hooks (mkdocs.yml `hooks:`): the pages that are not files under docs/.

* The tutorials: every notebooks/*.ipynb becomes the page tutorials/NAME.ipynb, rendered by
  mkdocs-jupyter with its saved outputs (execute: false). The notebooks stay in notebooks/
  (nothing is copied into docs/); the nav's Tutorials section lists them in order with
  their titles, and a notebook it does not list yet is added at the end of that section.
* A page added under docs/howto/, docs/explanation/, docs/reference/ or docs/tutorials/ that
  the nav does not list yet is added at the end of its section (list it in mkdocs.yml to
  give it its place and title).
* The command-line reference, reference/cli.md: generated from the `uvms` parser
  (docs/_hooks/cli_reference.py) at every build, so it cannot fall behind the flags (a flag
  added to a command is on the page at the next build; nothing to regenerate or commit).
  docs/reference/cli.md in the repository is a placeholder that says so (links to it hold
  in a repository browser too); the site shows the generated page instead.
* Links from a page to a notebook by its path in the repository (`../../notebooks/NAME.ipynb`,
  which a repository browser follows) go to its page on the site (tutorials/NAME.ipynb).
"""

from __future__ import annotations

import importlib.util
import json
import os
import re
from pathlib import Path

from mkdocs.plugins import event_priority
from mkdocs.structure.files import File

ROOT = Path(__file__).resolve().parents[2]
NOTEBOOKS = ROOT / "notebooks"
TUTORIALS = "tutorials"          # the nav section's pages: tutorials/NAME.ipynb
TUTORIALS_TITLE = "Tutorials"    # the nav section that holds them
SECTIONS = {"tutorials": TUTORIALS_TITLE, "howto": "How-to guides", "explanation": "Explanation",
            "reference": "Reference"}    # docs/DIR/*.md -> the nav section it belongs to
CLI_PAGE = "reference/cli.md"


def _cli_reference():
    spec = importlib.util.spec_from_file_location("uvms_cli_reference", Path(__file__).with_name("cli_reference.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def notebooks() -> list:
    """notebooks/*.ipynb, sorted by name."""
    return sorted(NOTEBOOKS.glob("*.ipynb"))


def _title(nb: Path) -> str:
    """The notebook's first markdown heading, or its file name."""
    for cell in json.loads(nb.read_text()).get("cells", []):
        if cell.get("cell_type") == "markdown":
            for line in "".join(cell.get("source", [])).splitlines():
                if line.startswith("#"):
                    return line.lstrip("#").strip()
    return nb.stem


def _uris(entries) -> set:
    out = set()
    for e in entries or []:
        if isinstance(e, str):
            out.add(e)
        elif isinstance(e, dict):
            for v in e.values():
                out |= _uris(v) if isinstance(v, list) else {v}
    return out


def on_config(config):
    """Every notebook in the Tutorials section of the nav, and every page of docs/DIR/ in the
    section of DIR (SECTIONS); those the nav lists keep their place."""
    docs = Path(config.docs_dir)
    for section in config.nav or []:
        if not isinstance(section, dict):
            continue
        (title, entries), = section.items()
        if not isinstance(entries, list):
            continue
        listed = _uris(entries)
        for d, t in SECTIONS.items():
            if t != title:
                continue
            for page in sorted((docs / d).glob("*.md")):
                uri = f"{d}/{page.name}"
                if uri not in listed and uri != CLI_PAGE:
                    entries.append(uri)
        if title == TUTORIALS_TITLE:
            for nb in notebooks():
                uri = f"{TUTORIALS}/{nb.name}"
                if uri not in listed:
                    entries.append({_title(nb): uri})
    return config


@event_priority(100)      # before mkdocs-jupyter's on_files, which turns .ipynb files into pages
def on_files(files, config):
    for nb in notebooks():
        uri = f"{TUTORIALS}/{nb.name}"
        if files.get_file_from_path(uri) is None:
            files.append(File.generated(config, uri, abs_src_path=str(nb)))
    placeholder = files.get_file_from_path(CLI_PAGE)    # docs/reference/cli.md: the parser's page instead
    if placeholder is not None:
        files.remove(placeholder)
    files.append(File.generated(config, CLI_PAGE, content=_cli_reference().page()))
    return files


def on_nav(nav, config, files):
    """mkdocs-jupyter wraps each notebook's File (its NotebookFile), and the wrapper finds its
    source through the docs directory, where these notebooks are not: give it the real path."""
    paths = {f"{TUTORIALS}/{nb.name}": str(nb) for nb in notebooks()}
    for f in files:
        if f.src_uri in paths and f.abs_src_path != paths[f.src_uri]:
            f.abs_src_path = paths[f.src_uri]
    return nav


_LINK = re.compile(r"(\]\()([^)\s#]+\.ipynb)(#[^)\s]*)?(\))")


def on_page_markdown(markdown, page, config, files):
    """A link to notebooks/NAME.ipynb by its repository path becomes a link to its page."""
    src = page.file.abs_src_path
    if not src:
        return markdown
    here = Path(src).parent

    def site(m):
        target = (here / m.group(2)).resolve()
        if target.parent != NOTEBOOKS.resolve():
            return m.group(0)
        uri = os.path.relpath(f"{TUTORIALS}/{target.name}", os.path.dirname(page.file.src_uri) or ".")
        return m.group(1) + uri.replace(os.sep, "/") + (m.group(3) or "") + m.group(4)

    return _LINK.sub(site, markdown)

