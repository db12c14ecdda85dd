"""Words around numbers in what etgl prints."""

from __future__ import annotations


def plural(count: int, noun: str, nouns: str | None = None) -> str:
    """The count and its noun, singular for exactly one: ``plural(1, "episode")`` is
    ``1 episode``, ``plural(1000, "trial")`` ``1,000 trials`` (``nouns``: an irregular
    plural)."""
    return f"{count:,} {noun if count == 1 else nouns or noun + 's'}"


def duration_text(seconds: float) -> str:
    """``1h05m``, ``3m07s``, ``42s``: a time span, whole seconds."""
    total = max(0, round(seconds))
    hours, rest = divmod(total, 3600)
    minutes, secs = divmod(rest, 60)
    if hours:
        return f"{hours}h{minutes:02d}m"
    return f"{minutes}m{secs:02d}s" if minutes else f"{secs}s"
