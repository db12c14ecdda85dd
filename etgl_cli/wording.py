"""Words around numbers in what etgl prints."""

from __future__ import annotations


def plural(count: int, noun: str, nouns: str | None = None) -> str:
    """The count and its noun, singular for exactly one: ``plural(1, "episode")`` is
    ``1 episode``, ``plural(1000, "trial")`` ``1,000 trials`` (``nouns``: an irregular
    plural)."""
    return f"{count:,} {noun if count == 1 else nouns or noun + 's'}"
