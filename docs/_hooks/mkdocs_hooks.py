"""MkDocs hooks (mkdocs.yml `hooks:`): the pages that are not files under docs/.

* The tutorials: every notebooks/*.ipynb becomes the page tutorials/NAME.ipynb, rendered by
  mkdocs-jupyter with its saved outputs (execute: false). The notebooks stay in notebooks/
  (nothing is copied into docs/); the nav's Tutorials section lists them in order with
  their titles, and a notebook it does not list yet is added at the end of that section.
* The command-line reference, docs/reference/cli.md, is generated from the `uvms` parser
  (docs/_hooks/cli_reference.py) and committed, so that it reads in the repository too; a
  build whose page differs from the parser's warns (and `mkdocs build --strict` fails) with
  the command that regenerates it (tests/test_docs.py checks the same).
"""

from __future__ import annotations

import importlib.util
import json
import logging
from pathlib import Path

from mkdocs.plugins import event_priority
from mkdocs.structure.files import File

ROOT = Path(__file__).resolve().parents[2]
NOTEBOOKS = ROOT / "notebooks"
TUTORIALS = "tutorials"          # the nav section's pages: tutorials/NAME.ipynb
TUTORIALS_TITLE = "Tutorials"    # the nav section that holds them
CLI_PAGE = "reference/cli.md"
log = logging.getLogger("mkdocs.hooks.uvms")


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
    """Every notebook in the Tutorials section of the nav (the listed ones keep their place)."""
    for section in config.nav or []:
        if isinstance(section, dict) and TUTORIALS_TITLE in section:
            listed = _uris(section[TUTORIALS_TITLE])
            for nb in notebooks():
                uri = f"{TUTORIALS}/{nb.name}"
                if uri not in listed:
                    section[TUTORIALS_TITLE].append({_title(nb): uri})
    return config


@event_priority(100)      # before mkdocs-jupyter's on_files, which turns .ipynb files into pages
def on_files(files, config):
    for nb in notebooks():
        uri = f"{TUTORIALS}/{nb.name}"
        if files.get_file_from_path(uri) is None:
            files.append(File.generated(config, uri, abs_src_path=str(nb)))
    return files


def on_pre_build(config):
    ref = _cli_reference()
    page = Path(config.docs_dir) / CLI_PAGE
    if not page.is_file() or page.read_text() != ref.page():
        log.warning(f"docs/{CLI_PAGE} is not what the parser gives: regenerate it with "
                    f"'{ref.REGENERATE}'")
