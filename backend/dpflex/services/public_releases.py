"""A release as anyone with its link sees it (docs/formats.md, Release exports): found by
the hash of its token only, never once revoked, and only its public snapshot."""

from __future__ import annotations

import re
from dataclasses import dataclass
from datetime import datetime
from typing import Any

from dpflex.storage import releases as release_repo
from dpflex.storage.database import Database

from .tokens import token_hash

_TOKEN = re.compile(r"^[A-Za-z0-9_-]{20,100}$")
"""The shape of a link's token; anything else is not looked up."""


@dataclass(frozen=True)
class PublicRelease:
    """What a release's public link shows.

    Attributes
    ----------
    timestamps : the released steps' timestamps as the profile gave them
    reference_kw : the released reference [kW]
    t_step_h : the step length [h]
    mechanism : ``laplace`` or ``gaussian``
    privacy : the public privacy figures
    released_at : when it was released (UTC)
    """

    timestamps: list[str]
    reference_kw: list[float]
    t_step_h: float
    mechanism: str
    privacy: dict[str, Any]
    released_at: datetime


def public_release(db: Database, token: str) -> PublicRelease | None:
    """The active release whose link has this token; None for a malformed, unknown or
    revoked token alike."""
    if not _TOKEN.fullmatch(token):
        return None
    with db.read() as session:
        row = release_repo.active_release_by_token_hash(session=session,
                                                        token_hash=token_hash(token))
    if row is None:
        return None
    return PublicRelease(timestamps=list(row.timestamps), reference_kw=list(row.reference_kw),
                         t_step_h=float(row.t_step_h), mechanism=row.mechanism,
                         privacy=dict(row.privacy), released_at=row.created_at)
