"""PV sources and the per-instant privacy ledger: every organisation gets a default PV
source that all its profiles join; the ledger keyed by a profile data fingerprint becomes
one spend per (source, instant, run) in ``privacy_spends``; existing releases move onto
their source's ledger (one spend per instant they covered, a run's second release adding
nothing), and a default source's Delta Q becomes the largest ``sensitivity_kw`` any of its
releases was made with (they were released under that claim), else stays unset. Budgets
and the audit log are kept.

Revision ID: 0008
Revises: 0007
Create Date: 2026-12-24
"""

from __future__ import annotations

import hashlib
import struct
from collections.abc import Sequence
from datetime import UTC, datetime
from typing import Any

import sqlalchemy as sa
from alembic import op

revision: str = "0008"
down_revision: str | None = "0007"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

_TZ = sa.DateTime(timezone=True)
_REBUILT = ("profiles", "releases")
DEFAULT_SOURCE_NAME = "Default"

_sources = sa.table(
    "pv_sources",
    sa.column("id", sa.Integer()),
    sa.column("organisation_id", sa.Integer()),
    sa.column("name", sa.String()),
    sa.column("sensitivity_kw", sa.Double()),
    sa.column("is_default", sa.Boolean()),
    sa.column("created_at", _TZ),
)
_spends = sa.table(
    "privacy_spends",
    sa.column("organisation_id", sa.Integer()),
    sa.column("source_id", sa.Integer()),
    sa.column("instant_utc", _TZ),
    sa.column("run_id", sa.Integer()),
    sa.column("release_id", sa.Integer()),
    sa.column("mechanism", sa.String()),
    sa.column("noise_scale_kw", sa.Double()),
    sa.column("created_at", _TZ),
)
_releases = sa.table(
    "releases",
    sa.column("id", sa.Integer()),
    sa.column("organisation_id", sa.Integer()),
    sa.column("run_id", sa.Integer()),
    sa.column("profile_id", sa.Integer()),
    sa.column("created_at", _TZ),
    sa.column("mechanism", sa.String()),
    sa.column("epsilon_per_step", sa.Double()),
    sa.column("step_starts", sa.JSON()),
    sa.column("privacy", sa.JSON()),
    sa.column("pv_source_id", sa.Integer()),
    sa.column("new_instants", sa.Integer()),
    sa.column("spend", sa.JSON()),
)


def _sqlite_sequences() -> dict[str, int]:
    """SQLite's autoincrement counters of the tables batch mode rebuilds (a rebuilt table
    would lose them, and deleted ids must never come back)."""
    bind = op.get_bind()
    if bind.dialect.name != "sqlite":
        return {}
    rows = bind.execute(sa.text("SELECT name, seq FROM sqlite_sequence")).all()
    return {str(name): int(seq) for name, seq in rows if name in _REBUILT}


def _restore_sqlite_sequences(sequences: dict[str, int]) -> None:
    bind = op.get_bind()
    for name, seq in sequences.items():
        updated = bind.execute(sa.text("UPDATE sqlite_sequence SET seq = :seq WHERE name = :n"),
                               {"seq": seq, "n": name})
        if updated.rowcount == 0:
            bind.execute(sa.text("INSERT INTO sqlite_sequence (name, seq) VALUES (:n, :seq)"),
                         {"seq": seq, "n": name})


def _utc(iso: str) -> datetime:
    t = datetime.fromisoformat(iso)
    return (t if t.tzinfo is not None else t.replace(tzinfo=UTC)).astimezone(UTC)


def _as_utc(t: datetime) -> datetime:
    return t.replace(tzinfo=UTC) if t.tzinfo is None else t.astimezone(UTC)


def _move_releases(bind: Any, default_source: dict[int, int]) -> dict[int, float]:
    """One spend per instant of each release (in release order; a run's instants already
    spent are not spent again). Returns the largest sensitivity_kw per source."""
    rows = bind.execute(sa.select(_releases).order_by(_releases.c.id)).mappings().all()
    spent: set[tuple[int, datetime, int]] = set()
    largest: dict[int, float] = {}
    for r in rows:
        source_id = default_source[int(r["organisation_id"])]
        privacy = dict(r["privacy"] or {})
        scale_kw = float(privacy.get("noise_scale_kw") or 0.0)
        sensitivity_kw = privacy.get("sensitivity_kw")
        if sensitivity_kw is not None:
            largest[source_id] = max(largest.get(source_id, 0.0), float(sensitivity_kw))
        created = _as_utc(r["created_at"])
        fresh = []
        for iso in r["step_starts"]:
            instant = _utc(str(iso))
            if r["run_id"] is not None:
                key = (source_id, instant, int(r["run_id"]))
                if key in spent:
                    continue
                spent.add(key)
            fresh.append({"organisation_id": r["organisation_id"], "source_id": source_id,
                          "instant_utc": instant, "run_id": r["run_id"],
                          "release_id": r["id"], "mechanism": r["mechanism"],
                          "noise_scale_kw": scale_kw, "created_at": created})
        if fresh:
            bind.execute(_spends.insert(), fresh)
        bind.execute(
            _releases.update().where(_releases.c.id == r["id"]).values(
                pv_source_id=source_id, new_instants=len(fresh),
                spend={"new_instants": len(fresh), "instants": len(r["step_starts"]),
                       "mechanism": r["mechanism"], "noise_scale_kw": scale_kw,
                       "epsilon_per_step": float(r["epsilon_per_step"]),
                       "moved_from_fingerprint_ledger": True}))
    return largest


def upgrade() -> None:
    bind = op.get_bind()
    sequences = _sqlite_sequences()
    op.create_table(
        "pv_sources",
        sa.Column("id", sa.Integer(), autoincrement=True, nullable=False),
        sa.Column("organisation_id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(length=200), nullable=False),
        sa.Column("sensitivity_kw", sa.Double(), nullable=True),
        sa.Column("latitude", sa.Double(), nullable=True),
        sa.Column("longitude", sa.Double(), nullable=True),
        sa.Column("is_default", sa.Boolean(), nullable=False),
        sa.Column("created_at", _TZ, nullable=False),
        sa.ForeignKeyConstraint(["organisation_id"], ["organisations.id"],
                                name=op.f("fk_pv_sources_organisation_id_organisations")),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_pv_sources")),
        sa.UniqueConstraint("organisation_id", "name",
                            name=op.f("uq_pv_sources_organisation_id_name")),
        sqlite_autoincrement=True,
    )
    op.create_index(op.f("ix_pv_sources_organisation_id"), "pv_sources", ["organisation_id"])
    now = datetime.now(UTC)
    org_ids = [int(i) for i in bind.execute(sa.text("SELECT id FROM organisations")).scalars()]
    if org_ids:
        bind.execute(_sources.insert(), [
            {"organisation_id": i, "name": DEFAULT_SOURCE_NAME, "sensitivity_kw": None,
             "is_default": True, "created_at": now} for i in org_ids])
    default_source = {
        int(o): int(s) for o, s in bind.execute(
            sa.select(_sources.c.organisation_id, _sources.c.id).where(_sources.c.is_default))}

    op.add_column("profiles", sa.Column("pv_source_id", sa.Integer(), nullable=True))
    bind.execute(sa.text(
        "UPDATE profiles SET pv_source_id = (SELECT s.id FROM pv_sources s WHERE "
        "s.organisation_id = profiles.organisation_id AND s.is_default)"))
    with op.batch_alter_table("profiles", table_kwargs={"sqlite_autoincrement": True}) as batch:
        batch.alter_column("pv_source_id", existing_type=sa.Integer(), nullable=False)
        batch.create_foreign_key(op.f("fk_profiles_pv_source_id_pv_sources"), "pv_sources",
                                 ["pv_source_id"], ["id"])
        batch.create_index(op.f("ix_profiles_pv_source_id"), ["pv_source_id"])

    op.create_table(
        "privacy_spends",
        sa.Column("id", sa.Integer(), autoincrement=True, nullable=False),
        sa.Column("organisation_id", sa.Integer(), nullable=False),
        sa.Column("source_id", sa.Integer(), nullable=False),
        sa.Column("instant_utc", _TZ, nullable=False),
        sa.Column("run_id", sa.Integer(), nullable=True),
        sa.Column("release_id", sa.Integer(), nullable=False),
        sa.Column("mechanism", sa.String(length=16), nullable=False),
        sa.Column("noise_scale_kw", sa.Double(), nullable=False),
        sa.Column("created_at", _TZ, nullable=False),
        sa.ForeignKeyConstraint(["organisation_id"], ["organisations.id"],
                                name=op.f("fk_privacy_spends_organisation_id_organisations")),
        sa.ForeignKeyConstraint(["source_id"], ["pv_sources.id"],
                                name=op.f("fk_privacy_spends_source_id_pv_sources")),
        sa.ForeignKeyConstraint(["release_id"], ["releases.id"],
                                name=op.f("fk_privacy_spends_release_id_releases")),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_privacy_spends")),
        sa.UniqueConstraint("source_id", "instant_utc", "run_id",
                            name=op.f("uq_privacy_spends_source_id_instant_utc_run_id")),
        sqlite_autoincrement=True,
    )
    op.create_index(op.f("ix_privacy_spends_organisation_id"), "privacy_spends",
                    ["organisation_id"])
    op.create_index(op.f("ix_privacy_spends_release_id"), "privacy_spends", ["release_id"])

    op.add_column("releases", sa.Column("pv_source_id", sa.Integer(), nullable=True))
    op.add_column("releases", sa.Column("new_instants", sa.Integer(), nullable=True))
    op.add_column("releases", sa.Column("spend", sa.JSON(), nullable=True))
    largest = _move_releases(bind, default_source)
    for source_id, sensitivity_kw in largest.items():
        bind.execute(_sources.update().where(_sources.c.id == source_id)
                     .values(sensitivity_kw=sensitivity_kw))
    op.drop_index(op.f("ix_releases_ledger_id"), table_name="releases")
    with op.batch_alter_table("releases", table_kwargs={"sqlite_autoincrement": True}) as batch:
        batch.drop_constraint(op.f("fk_releases_ledger_id_privacy_ledgers"), type_="foreignkey")
        batch.drop_column("ledger_id")
        batch.drop_column("data_fingerprint")
        for column in ("pv_source_id", "new_instants"):
            batch.alter_column(column, existing_type=sa.Integer(), nullable=False)
        batch.alter_column("spend", existing_type=sa.JSON(), nullable=False)
        batch.create_foreign_key(op.f("fk_releases_pv_source_id_pv_sources"), "pv_sources",
                                 ["pv_source_id"], ["id"])
        batch.create_index(op.f("ix_releases_pv_source_id"), ["pv_source_id"])
    op.drop_index(op.f("ix_privacy_ledgers_organisation_id"), table_name="privacy_ledgers")
    op.drop_table("privacy_ledgers")
    _restore_sqlite_sequences(sequences)


def _fingerprint(bind: Any, profile_id: int | None, release_id: int) -> str:
    """The 0004 ledger key of a profile's data (SHA-256 of its instants and pv_kw); for a
    deleted profile, a key of the release alone."""
    points = [] if profile_id is None else bind.execute(sa.text(
        "SELECT timestamp, pv_kw FROM profile_points WHERE profile_id = :p ORDER BY step"),
        {"p": profile_id}).all()
    if not points:
        return hashlib.sha256(f"dpflex-release-{release_id}".encode()).hexdigest()
    digest = hashlib.sha256(b"dpflex-profile-data-v1")
    digest.update(struct.pack("<q", len(points)))
    epoch = datetime(1970, 1, 1, tzinfo=UTC)
    for stamp, pv in points:
        d = _utc(str(stamp)) - epoch
        us = (d.days * 86_400 + d.seconds) * 1_000_000 + d.microseconds
        digest.update(struct.pack("<qd", us, float(pv) + 0.0))
    return digest.hexdigest()


def downgrade() -> None:
    bind = op.get_bind()
    sequences = _sqlite_sequences()
    op.create_table(
        "privacy_ledgers",
        sa.Column("id", sa.Integer(), autoincrement=True, nullable=False),
        sa.Column("organisation_id", sa.Integer(), nullable=False),
        sa.Column("data_fingerprint", sa.String(length=64), nullable=False),
        sa.Column("created_at", _TZ, nullable=False),
        sa.ForeignKeyConstraint(["organisation_id"], ["organisations.id"],
                                name=op.f("fk_privacy_ledgers_organisation_id_organisations")),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_privacy_ledgers")),
        sa.UniqueConstraint("organisation_id", "data_fingerprint",
                            name=op.f("uq_privacy_ledgers_organisation_id_data_fingerprint")),
        sqlite_autoincrement=True,
    )
    op.create_index(op.f("ix_privacy_ledgers_organisation_id"), "privacy_ledgers",
                    ["organisation_id"])
    op.add_column("releases", sa.Column("ledger_id", sa.Integer(), nullable=True))
    op.add_column("releases", sa.Column("data_fingerprint", sa.String(length=64), nullable=True))
    ledgers: dict[tuple[int, str], int] = {}
    now = datetime.now(UTC)
    for rid, org_id, profile_id in bind.execute(sa.text(
            "SELECT id, organisation_id, profile_id FROM releases ORDER BY id")).all():
        fp = _fingerprint(bind, profile_id, int(rid))
        key = (int(org_id), fp)
        if key not in ledgers:
            bind.execute(sa.text("INSERT INTO privacy_ledgers (organisation_id, "
                                 "data_fingerprint, created_at) VALUES (:o, :f, :t)"),
                         {"o": org_id, "f": fp, "t": now})
            ledgers[key] = int(bind.execute(sa.text(
                "SELECT id FROM privacy_ledgers WHERE organisation_id = :o AND "
                "data_fingerprint = :f"), {"o": org_id, "f": fp}).scalar_one())
        bind.execute(sa.text("UPDATE releases SET ledger_id = :l, data_fingerprint = :f "
                             "WHERE id = :r"), {"l": ledgers[key], "f": fp, "r": rid})
    op.drop_index(op.f("ix_privacy_spends_release_id"), table_name="privacy_spends")
    op.drop_index(op.f("ix_privacy_spends_organisation_id"), table_name="privacy_spends")
    op.drop_table("privacy_spends")
    op.drop_index(op.f("ix_releases_pv_source_id"), table_name="releases")
    with op.batch_alter_table("releases", table_kwargs={"sqlite_autoincrement": True}) as batch:
        batch.drop_constraint(op.f("fk_releases_pv_source_id_pv_sources"), type_="foreignkey")
        batch.drop_column("pv_source_id")
        batch.drop_column("new_instants")
        batch.drop_column("spend")
        batch.alter_column("ledger_id", existing_type=sa.Integer(), nullable=False)
        batch.alter_column("data_fingerprint", existing_type=sa.String(length=64),
                           nullable=False)
        batch.create_foreign_key(op.f("fk_releases_ledger_id_privacy_ledgers"),
                                 "privacy_ledgers", ["ledger_id"], ["id"])
        batch.create_index(op.f("ix_releases_ledger_id"), ["ledger_id"])
    op.drop_index(op.f("ix_profiles_pv_source_id"), table_name="profiles")
    with op.batch_alter_table("profiles", table_kwargs={"sqlite_autoincrement": True}) as batch:
        batch.drop_constraint(op.f("fk_profiles_pv_source_id_pv_sources"), type_="foreignkey")
        batch.drop_column("pv_source_id")
    op.drop_index(op.f("ix_pv_sources_organisation_id"), table_name="pv_sources")
    op.drop_table("pv_sources")
    _restore_sqlite_sequences(sequences)
