"""Where a command will write, checked before it does any work.

``evaluate --video``, ``export --out``, ``report``/``plot --out`` (and ``evaluate``'s folders)
call these first, so that a path that cannot be written (a file where a folder must be, a
folder where a file must be, a read-only or virtual file system such as ``/proc``) is one
``UserError`` before minutes of episodes or exports, never an ``OSError`` after them. Nothing
is created: the nearest folder that exists is probed with a temporary file, removed at once.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

from etgl_cli.errors import UserError


def check_output_file(path: Path, option: str, if_folder: str) -> Path:
    """``path`` can be written as a file (it may exist, as a file); ``option`` names it in
    messages (``--video``), ``if_folder`` says what to do when it is a folder."""
    if path.is_dir():
        raise UserError(f"{option} '{path}' is a folder; {if_folder}.")
    if path.exists():
        if not path.is_file():
            raise UserError(f"{option} '{path}' is not a regular file (a device, pipe or socket).")
        if not os.access(path, os.W_OK):
            raise UserError(f"{option} '{path}' cannot be written: it is read-only.")
        return path
    _check_creatable(path, option)
    return path


def check_output_folder(path: Path, option: str) -> Path:
    """``path`` is, or can be created as, a folder that takes new files."""
    if path.exists() and not path.is_dir():
        raise UserError(f"{option} '{path}' is a file; give a folder (it is created).")
    _check_creatable(path, option)
    return path


def _check_creatable(path: Path, option: str) -> None:
    """The nearest existing folder on the way to ``path`` takes a new file."""
    nearest = path.absolute()
    while not nearest.exists() and nearest != nearest.parent:
        nearest = nearest.parent
    if not nearest.is_dir():
        raise UserError(
            f"{option} '{path}' cannot be created: '{nearest}' is a file, not a folder."
        )
    try:
        handle, probe = tempfile.mkstemp(prefix=".etgl-probe-", dir=nearest)
    except OSError as err:
        raise UserError(
            f"{option} '{path}' cannot be written: the folder '{nearest}' takes no new files "
            f"({err.strerror or err}). Give a path in a folder you can write to."
        ) from None
    os.close(handle)
    with contextlib.suppress(OSError):
        os.unlink(probe)
