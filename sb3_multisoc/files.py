"""Crash-safe file writes: every run artifact (models, checkpoints, tables, CSVs, plots) goes through here."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any


def _temporary_name(path: Path) -> Path:
    """Hidden sibling ``.<name>.tmp<pid>``: never mistaken for a model (it does not end in ``.zip``)."""
    return path.with_name(f".{path.name}.tmp{os.getpid()}")


def _replace_durably(tmp: Path, path: Path) -> None:
    """Flush ``tmp`` to disk, rename it to ``path`` and flush the directory entry, so that after a crash
    ``path`` holds either the previous or the new complete file."""
    with open(tmp, "rb") as handle:
        os.fsync(handle.fileno())
    os.replace(tmp, path)
    try:
        directory = os.open(path.parent, os.O_RDONLY)
    except OSError:  # e.g. platforms that cannot open directories
        return
    try:
        os.fsync(directory)
    except OSError:
        pass
    finally:
        os.close(directory)


def atomic_write(path: str | Path, write: Callable[[Path], Any]) -> Path:
    """Write a file so that ``path`` only ever holds a complete version of it.

    ``write(tmp)`` writes a hidden temporary sibling ``.<name>.tmp<pid>`` (which never ends in the final
    suffix, so it is not mistaken for a model or a table), which is then flushed and renamed over ``path``.
    The temporary file is removed if ``write`` fails.

    :param path: final path; its directory is created
    :param write: writes the content to the path it is given
    :return: ``path``
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _temporary_name(path)
    try:
        try:
            write(tmp)
        except Exception as error:
            interrupt = _interrupt_behind(error)
            if interrupt is not None:
                # Ctrl-C (or SIGTERM, see training.TrainingTerminated) landed inside the writer, and a cleanup
                # there failed on the half-written file (torch's zip writer raises RuntimeError on exit): the
                # caller must see the interrupt, e.g. to save interrupted.zip, not the writer's error
                raise interrupt from None
            raise
        _replace_durably(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def _interrupt_behind(error: BaseException) -> BaseException | None:
    """The KeyboardInterrupt (or other non-``Exception`` interrupt) that ``error`` was raised while handling."""
    seen = set()
    context = error.__context__
    while context is not None and id(context) not in seen:
        if not isinstance(context, Exception):
            return context
        seen.add(id(context))
        context = context.__context__
    return None


def atomic_write_text(path: str | Path, text: str) -> Path:
    """:func:`atomic_write` of a text file."""
    return atomic_write(path, lambda tmp: tmp.write_text(text))


def read_yaml(path: str | Path, what: str = "YAML file") -> Any:
    """The content of a YAML file, with one clear error for a missing or malformed one.

    :param path: the file
    :param what: what the file is, for the error (``"grid file"``, ``"config file"``)
    :raises ValueError: naming the file (and the line and column of a syntax error)
    """
    import yaml

    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{what} {str(path)!r} does not exist")
    try:
        return yaml.safe_load(path.read_text())
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        where = f", line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(error, "problem", None) or str(error).splitlines()[0]
        raise ValueError(f"{what} {str(path)!r}{where}: {problem}") from None
