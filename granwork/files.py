"""Reading a user's text file with one-line errors naming it (missing, a folder, unreadable, not UTF-8)."""
from __future__ import annotations

from pathlib import Path

from granwork.errors import InputError


def read_text(path, kind: str) -> str:
    """The UTF-8 text of ``path`` (a path, or a packaged resource); ``kind`` names what it should
    be ("JSON", "experiment TOML")."""
    try:
        raw = (path if hasattr(path, "read_bytes") else Path(path)).read_bytes()
    except FileNotFoundError:
        raise InputError(str(path), "no such file") from None
    except IsADirectoryError:
        raise InputError(str(path), f"is a folder, expected a {kind} file") from None
    except OSError as err:
        raise InputError(str(path), f"cannot be read ({err.strerror})") from None
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        raise InputError(str(path), f"is not a UTF-8 {kind} text file") from None
