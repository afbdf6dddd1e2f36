"""Reading an input file's text (model files here; the CLI's other input files through
`sweeps.config.files`): a missing path, a directory, an unreadable, binary or empty file is a
`ModelError` of one line, never a traceback."""

from __future__ import annotations

import tomllib
from pathlib import Path

from .model_table import ModelError


def read_text(path, what="a model file") -> str:
    """The text of an input file (`what` it should be, for the messages); a ModelError of one
    line for a path that is missing, a directory or another non-file, unreadable, binary (not
    UTF-8 text) or empty."""
    path = Path(path)
    if path.is_dir():
        raise ModelError(f"{path}: is a directory, not {what}")
    if path.exists() and not path.is_file():
        raise ModelError(f"{path}: is not a regular file, not {what}")
    try:
        raw = path.read_bytes()
    except (FileNotFoundError, NotADirectoryError):
        raise ModelError(f"{path}: no such file") from None
    except OSError as e:
        raise ModelError(f"{path}: cannot be read ({e.strerror or type(e).__name__})") from None
    try:
        if b"\0" in raw:
            raise UnicodeError
        text = raw.decode("utf-8")
    except UnicodeError:
        raise ModelError(f"{path}: is a binary file, not {what}") from None
    if not text.strip():
        raise ModelError(f"{path}: is empty, not {what}")
    return text


def read_toml(path, what="a model file") -> dict:
    """The parsed TOML of an input file (`read_text`; ModelError on malformed TOML)."""
    try:
        return tomllib.loads(read_text(path, what))
    except tomllib.TOMLDecodeError as e:
        raise ModelError(f"{path}: malformed TOML ({e})") from None
