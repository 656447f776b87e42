"""Wording shared by error messages, figures and pages (no HTTP, no SQL)."""

from __future__ import annotations


def plural(n: int, noun: str) -> str:
    """``n`` and ``noun``, in the plural unless ``n`` is 1: "1 building", "6 buildings"."""
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"
