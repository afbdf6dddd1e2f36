"""Every input file a command reads, read one way: `read_text` / `read_toml` (UsageError of one
line naming the flag and the file).

A path that is a directory, missing, unreadable, binary or empty is refused (the checks of
`uvms_jax.io.read_text`); for a directory that holds the file the flag expects (`gains.toml`
of a tune run, or its one file of that kind) the message says "did you mean DIR/FILE?". A
TOML file of another kind (a gains file given as --model, a sweep design as --config) is
refused naming what was expected and what the file looks like, from its top-level tables.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

from ..errors import UsageError

# kind: (what it is, the flag that takes it, file names a run directory holds it under,
# "no such ..." when the path does not exist)
KINDS = {
    "model": ("model file (docs/formats.md#model)", "--model", (), "file"),
    "urdf": ("URDF model (XML)", "--model", (), "file"),
    "hydro": ("hydrodynamics side file (docs/formats.md#hydro)", "--hydro", (), "file"),
    "gains": ("gains file (docs/formats.md#gains)", "--gains", ("gains.toml",), "gains file"),
    "design": ("sweep design (docs/formats.md#design)", "uvms sweep", (), "design file"),
    "uncertainty": ("uncertainty file (docs/formats.md#uncertainty)", "--uncertainty", (), "uncertainty file"),
    "tune": ("tune config (docs/formats.md#tune)", "--config", (), "config file"),
    "sensors": ("sensors file (docs/formats.md#sensors)", "--sensors", (), "sensors file"),
    "mission": ("mission file (docs/missions.md)", "--mission", (), "mission file"),
    "params": ("ArduPilot parameter file (docs/formats.md#params)", "--params", (), "parameter file"),
    "logs": ("log map file (docs/formats.md#logs)", "--logs", (), "map file"),
}
# the argparse dest of every flag that takes a file -> its kind (a --model ending in .urdf: "urdf")
FLAG_KINDS = {"model": "model", "hydro": "hydro", "gains": "gains", "design": "design", "uncertainty": "uncertainty",
              "config": "tune", "sensors": "sensors", "mission": "mission", "params": "params", "logs": "logs"}
TEXT_KINDS = ("params",)     # kinds that are not TOML (.params lines)
# the kinds a file of each kind may look like (a side file has the model file's layout)
ACCEPTS = {"hydro": ("model",)}
_SCAN = 50                 # directory entries looked at for a "did you mean" suggestion


def _what(kind, docs=False) -> str:
    """'a gains file' (docs: with its section of docs/formats.md), 'an uncertainty file', ..."""
    what = KINDS[kind][0] if docs else KINDS[kind][0].split(" (")[0]
    return ("an " if what[0] in "aeiou" else "a ") + what


def looks_like(data: dict):
    """The kind of a parsed TOML file from its top-level tables, or None when unrecognisable."""
    from uvms_jax.controllers import REGISTRY as GAINS          # the built-ins' gains tables
    keys = set(data)
    for kind, table in (("design", "sweep"), ("tune", "tune"), ("sensors", "sensors"),
                        ("uncertainty", "uncertainty"), ("uncertainty", "montecarlo"), ("mission", "mission")):
        if table in keys:
            return kind
    if keys and keys <= set(GAINS):
        return "gains"
    if keys & {"tip", "current", "initial"}:      # [joints] alone: a gains file of a user's controller too
        return "mission"
    if keys & {"vehicle", "arm", "model"}:
        return "model"
    return None


def _kind_of_file(path: Path):
    """The kind of a file in a directory (a suggestion only: any error gives None)."""
    if path.suffix == ".urdf":
        return "urdf"
    try:
        return looks_like(tomllib.loads(path.read_text()))
    except (OSError, UnicodeError, tomllib.TOMLDecodeError):
        return None


def _suggest(directory: Path, kind: str):
    """The file a directory most likely stands for: the kind's own name (gains.toml of a tune
    run), else its one .toml (or, for --model, .urdf) file of that kind; None if none or several."""
    for name in KINDS[kind][2]:
        if (directory / name).is_file():
            return directory / name
    accepts = ("model", "urdf") if kind in ("model", "urdf") else ACCEPTS.get(kind, (kind,))
    try:
        entries = sorted(directory.iterdir())[:_SCAN]
    except OSError:
        return None
    found = [p for p in entries if p.suffix in (".toml", ".urdf") and p.is_file() and _kind_of_file(p) in accepts]
    return found[0] if len(found) == 1 else None


def read_text(path, kind: str, flag: str | None = None) -> str:
    """The text of the file `path` given to `flag` (default: the kind's flag) as a `kind` file
    (a key of KINDS); UsageError when it is not a readable, non-empty text file."""
    import uvms_jax.io as io
    flag = flag or KINDS[kind][1]
    p = Path(path)
    if p.is_dir():
        hint = _suggest(p, kind)
        raise UsageError(f"{flag} {path}: is a directory, not {_what(kind)}"
                         + (f"; did you mean {flag} {hint}?" if hint else ""))
    if not (p.exists() or p.is_symlink()):
        raise UsageError(f"{flag} {path}: no such {KINDS[kind][3]}")
    try:
        return io.read_text(p, _what(kind))
    except ValueError as e:
        raise UsageError(f"{flag} {e}") from None


def read_toml(path, kind: str, flag: str | None = None) -> dict:
    """The parsed TOML of `path` as a `kind` file (`read_text`); UsageError when it is malformed,
    holds nothing, or looks like a file of another kind."""
    flag = flag or KINDS[kind][1]
    text = read_text(path, kind, flag)
    if text.lstrip().startswith("<"):
        raise UsageError(f"{flag} {path}: looks like XML (a URDF?), not {_what(kind, True)}"
                         + ("; a URDF model file must end in .urdf" if kind == "model" else ""))
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise UsageError(f"{flag} {path}: malformed TOML ({e})") from None
    if not data:
        raise UsageError(f"{flag} {path}: holds only comments, not {_what(kind, True)}")
    check_kind(data, path, kind, flag)
    return data


def check_kind(data: dict, path, kind: str, flag: str | None = None) -> None:
    """UsageError when parsed `data` looks like a file of another kind than `kind`."""
    seen = looks_like(data)
    if seen is not None and seen not in ACCEPTS.get(kind, (kind,)):
        raise UsageError(f"{flag or KINDS[kind][1]} {path}: expected {_what(kind, True)}, but this looks like "
                         f"{_what(seen)} ({KINDS[seen][1]})")


def check_urdf(path) -> None:
    """`path` (--model FILE.urdf) is a readable text file that is not a TOML file of a known
    kind (the URDF itself is read by `uvms_jax.urdf.load_urdf`)."""
    text = read_text(path, "urdf")
    if not text.lstrip().startswith("<"):
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError:
            return                                  # not TOML either: the XML parser says why
        if looks_like(data) == "model":
            raise UsageError(f"--model {path}: is a TOML model file, not a URDF: name it .toml "
                             "(--model reads a file ending in .urdf as XML)")
        check_kind(data, path, "urdf")


def check_inputs(args) -> None:
    """Read every input file named on the command line (`FLAG_KINDS`) once, before any work:
    a bad file exits here, whatever reads it later."""
    for dest, kind in FLAG_KINDS.items():
        path = getattr(args, dest, None)
        if isinstance(path, str):
            if dest == "model" and path.endswith(".urdf"):
                check_urdf(path)
            elif kind in TEXT_KINDS:                    # not TOML: their own readers parse them
                read_text(path, kind)
            elif dest == "mission":                     # uvms tune takes several: A.toml,B.toml
                for one in (p.strip() for p in path.split(",") if p.strip()):
                    read_toml(one, kind)
            else:
                read_toml(path, kind)
