"""The command-line reference page (docs/reference/cli.md), generated from the `uvms` parser.

`page()` is the page's markdown: for `uvms` and for every command of
`sweeps.commands.REGISTRY` (and any nested subcommand), what `uvms COMMAND --help` prints,
at a fixed width. The site's build makes the page from it every time
(docs/_hooks/mkdocs_hooks.py: it is not a file in the repository, so it cannot fall behind the
parser), and tests/test_docs.py checks that every option string of every command is on it.
`python docs/_hooks/cli_reference.py` prints it.
"""

from __future__ import annotations

import argparse
import contextlib
import os

WIDTH = 100          # the help texts' wrapping width on the page (COLUMNS)

INTRO = """\
# Command line

Every flag of every command, as `uvms COMMAND --help` prints it. This page is generated
from the parser itself (`sweeps/cli.py`, one subparser per module of `sweeps/commands/`) by
`docs/_hooks/cli_reference.py` each time the site is built, so it lists exactly the flags the
code accepts (a test fails if a flag is missing from it).

Flags shared by the mission commands: `--preset` (`phoenix_smart3s` default,
`romeo_maris`, `bluerov2_heavy_alpha5`), `--model FILE` (a TOML model in the preset
format, or a `.urdf` with `--hydro FILE.toml`), `--scenario`, `--controller`,
`--gains FILE`, `--duration`, `--seed` (with `--uncertainty FILE` or `--sensors FILE` on
simulate), `--x64`, `--current-model fossen|relative` (every mission command), `--out DIR`,
`--quiet`, `--no-cache`. The loop's timing and sensing (every mission command; the defaults
give the paper's ideal 100 Hz loop): `--control-dt`, `--substeps`, `--delay`, `--sensors`
([the realistic plant](../explanation/realistic-plant.md)). Bad input exits with status 2
and one line naming what to fix. Every file a flag reads is described in
[Input file formats](../formats.md); what each command writes, in
[Output files](outputs.md).

`uvms --version` prints the version (it is also the `version` key of every
`manifest.json`).
"""


@contextlib.contextmanager
def _columns(width: int):
    """argparse wraps to $COLUMNS: fix it while the help is formatted."""
    old = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = str(width)
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("COLUMNS", None)
        else:
            os.environ["COLUMNS"] = old


def build_parser() -> argparse.ArgumentParser:
    """The `uvms` parser (sweeps.cli.build_parser: every command of sweeps.commands.REGISTRY)."""
    from sweeps.cli import build_parser as build
    return build()


def subcommands(parser: argparse.ArgumentParser, prefix: str = "uvms") -> list:
    """[(name, parser, one-line help)] of `parser` and every subcommand below it, depth first
    in the order `--help` lists them: ("uvms", top, ""), ("uvms simulate", ..., "..."), ..."""
    out = [(prefix, parser, "")]
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            helps = {a.dest: a.help or "" for a in action._choices_actions}
            for name, sub in action.choices.items():
                for full, p, h in subcommands(sub, f"{prefix} {name}"):
                    out.append((full, p, h or helps.get(name, "")))
    return out


def option_strings(parser: argparse.ArgumentParser) -> list:
    """Every option string of `parser` (`--out`, `-h`, ...) and the metavar (or name) of
    every positional argument, subcommand selectors left out."""
    out = []
    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            continue
        if a.option_strings:
            out += list(a.option_strings)
        elif a.metavar is not None:
            out.append(str(a.metavar))
        elif a.choices:                      # argparse shows {a,b} for a positional with choices
            out.append("{" + ",".join(map(str, a.choices)) + "}")
        else:
            out.append(a.dest)
    return out


def anchor(name: str) -> str:
    """The heading anchor of `## name` ("uvms check-controller" -> "uvms-check-controller")."""
    return name.replace(" ", "-")


def page(width: int = WIDTH) -> str:
    """The reference page's markdown."""
    commands = subcommands(build_parser())
    lines = [INTRO, "| command | what it does |", "|---|---|"]
    for name, _, summary in commands[1:]:
        lines.append(f"| [`{name}`](#{anchor(name)}) | {summary.replace('<', '&lt;').replace('|', '&#124;')} |")
    lines.append("")
    with _columns(width):
        for name, parser, summary in commands:
            lines += [f"## {name}", ""]
            if summary:
                lines += [summary[:1].upper() + summary[1:] + ".", ""]
            lines += ["```text", parser.format_help().rstrip(), "```", ""]
    return "\n".join(lines)


if __name__ == "__main__":
    import sys
    sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[2]))   # the repository root
    sys.stdout.write(page())
