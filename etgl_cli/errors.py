"""One error type for user mistakes: the CLI turns it into exit 2 and a short paragraph.

``check_memory`` turns an allocation that cannot fit into such a mistake before anything is
allocated (or written): components call it at build time with their worst-case size.
"""

from __future__ import annotations

import contextlib
import difflib
import os
import sys
from collections.abc import Iterable
from pathlib import Path

CGROUP_LIMITS = ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes")
"""Where a container's memory limit is read (cgroup v2, then v1)."""


class UserError(Exception):
    """A mistake in what the user asked for (names, values, files), never a bug.

    The message is one paragraph naming the offending value and what would work instead.
    """


class ArgumentError(UserError, TypeError):
    """The Python API was given an argument it does not take (a misspelt keyword, a value of
    the wrong type); the message names the argument and what it takes."""


class ObservationError(UserError, ValueError):
    """``Agent.act`` was given something that is not an observation of the agent's env (a
    missing key, the wrong shape, NaN or inf); the message names the shapes it takes."""


MESSAGE_VALUE_CHARS = 80  # a value echoed in an error is cut to this (a 100 KB --set...)


def cut_for_message(text: str) -> str:
    """A user's value as a message echoes it: at most ``MESSAGE_VALUE_CHARS`` characters, a
    longer one cut, saying how long it was."""
    if len(text) <= MESSAGE_VALUE_CHARS:
        return text
    return f"{text[: MESSAGE_VALUE_CHARS - 20]}... ({len(text):,} characters)"


def did_you_mean(
    word: str, choices: Iterable[str], cutoff: float = 0.5, prefer: str | None = None
) -> str:
    """`` Did you mean 'x'?`` for the likeliest choice, or "": a choice that ``word`` begins
    (``prefer``, a default, first among them, then the shortest), else the most similar one
    (similarity >= ``cutoff``)."""
    options = list(choices)
    starts = [c for c in options if c.lower().startswith(word.lower()) and c != word]
    if len(word) >= 2 and starts:
        ranked = sorted(starts, key=lambda c: (c != prefer, len(c), options.index(c)))
        return f" Did you mean '{ranked[0]}'?"
    close = difflib.get_close_matches(word, options, n=1, cutoff=cutoff)
    return f" Did you mean '{close[0]}'?" if close else ""


def closest_names(
    word: str, choices: Iterable[str], prefer: str | None = None, most: int = 8
) -> str:
    """`` Did you mean one of 'a', 'b'?``: every choice ``word`` begins (``prefer`` first, then
    in ``choices``' order; at most ``most`` named, then how many more), else the most similar
    ones (difflib similarity >= 0.6 and within 0.1 of the best), else "". For names that share
    prefixes (a family of presets), where one guess would be arbitrary."""
    options = list(choices)
    starts = [c for c in options if c.lower().startswith(word.lower()) and c != word]
    if len(word) >= 2 and starts:
        names = sorted(starts, key=lambda c: (c != prefer, options.index(c)))
    else:
        score = {c: difflib.SequenceMatcher(None, word, c).ratio() for c in options}
        best = max(score.values(), default=0.0)
        names = [
            c for c in sorted(options, key=lambda c: -score[c]) if score[c] >= max(0.6, best - 0.1)
        ]
    if not names:
        return ""
    if len(names) == 1:
        return f" Did you mean '{names[0]}'?"
    shown = ", ".join(f"'{n}'" for n in names[:most])
    more = f" (or {len(names) - most} more starting with '{word}')" if len(names) > most else ""
    return f" Did you mean one of {shown}{more}?"


def warn(message: str) -> None:
    """One ``warning:`` paragraph on stderr: something the user should know that does not
    stop the work (a tracker that dropped out, a damaged index rebuilt)."""
    print(f"warning: {message}", file=sys.stderr, flush=True)


def memory_limit() -> int | None:
    """Bytes this process can ever use: physical memory, or a lower cgroup limit; None if
    neither can be read."""
    limits = []
    with contextlib.suppress(AttributeError, OSError, ValueError):  # not POSIX
        limits.append(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    for path in CGROUP_LIMITS:
        try:
            text = Path(path).read_text().strip()
        except OSError:
            continue
        if text.isdigit():  # "max" = no limit
            limits.append(int(text))
    return min(limits) if limits else None


def check_memory(nbytes: float, what: str, fix: str) -> None:
    """Raise ``UserError`` if ``what`` needs more than all the memory this machine has.

    ``nbytes`` is the worst case (e.g. a buffer filled to capacity): numpy commits zeroed
    pages only when written, so without this check the run would start, write its folder and
    die of a MemoryError (or the OOM killer) hours later.
    """
    limit = memory_limit()
    if limit is not None and nbytes > limit:
        raise UserError(
            f"{what} would need {nbytes / 2**30:,.1f} GiB of memory, more than the "
            f"{limit / 2**30:,.1f} GiB this machine has; {fix}."
        )
