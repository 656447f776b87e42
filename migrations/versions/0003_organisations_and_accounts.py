"""Organisations, users, sessions, API keys, sign-in links and failures, audit log;
every fleet, profile and run belongs to an organisation (existing ones to ``Local``).

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-15
"""

from __future__ import annotations

from collections.abc import Sequence
from datetime import UTC, datetime

import sqlalchemy as sa
from alembic import op

revision: str = '0003'
down_revision: str | None = '0002'
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

_TZ = sa.DateTime(timezone=True)
_OWNED = ('fleets', 'profiles', 'runs')
_KEYED = ('fleets', 'profiles')
#: rough size of one stored building / profile step [bytes], for rows stored before
#: the file size was kept
_BYTES_PER_BUILDING = 120
_BYTES_PER_STEP = 90


def _sqlite_sequences() -> dict[str, int]:
    """SQLite's autoincrement counters (a table rebuilt by batch mode would lose them,
    and deleted ids must never come back)."""
    bind = op.get_bind()
    if bind.dialect.name != 'sqlite':
        return {}
    rows = bind.execute(sa.text("SELECT name, seq FROM sqlite_sequence")).all()
    return {str(name): int(seq) for name, seq in rows}


def _restore_sqlite_sequences(sequences: dict[str, int]) -> None:
    bind = op.get_bind()
    for name, seq in sequences.items():
        if name not in _OWNED:
            continue
        updated = bind.execute(sa.text("UPDATE sqlite_sequence SET seq = :seq WHERE name = :n"),
                               {"seq": seq, "n": name})
        if updated.rowcount == 0:
            bind.execute(sa.text("INSERT INTO sqlite_sequence (name, seq) VALUES (:n, :seq)"),
                         {"seq": seq, "n": name})


def upgrade() -> None:
    op.create_table('organisations',
    sa.Column('id', sa.Integer(), autoincrement=True, nullable=False),
    sa.Column('name', sa.String(length=200), nullable=False),
    sa.Column('created_at', _TZ, nullable=False),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_organisations')),
    sa.UniqueConstraint('name', name=op.f('uq_organisations_name')),
    sqlite_autoincrement=True,
    )
    op.create_table('users',
    sa.Column('id', sa.Integer(), autoincrement=True, nullable=False),
    sa.Column('organisation_id', sa.Integer(), nullable=False),
    sa.Column('email', sa.String(length=320), nullable=False),
    sa.Column('role', sa.String(length=16), nullable=False),
    sa.Column('password_hash', sa.String(length=300), nullable=True),
    sa.Column('password_changed_at', _TZ, nullable=True),
    sa.Column('created_at', _TZ, nullable=False),
    sa.ForeignKeyConstraint(['organisation_id'], ['organisations.id'],
                            name=op.f('fk_users_organisation_id_organisations')),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_users')),
    sa.UniqueConstraint('email', name=op.f('uq_users_email')),
    sqlite_autoincrement=True,
    )
    op.create_index(op.f('ix_users_organisation_id'), 'users', ['organisation_id'])
    op.create_table('sessions',
    sa.Column('id', sa.Integer(), autoincrement=True, nullable=False),
    sa.Column('token_hash', sa.String(length=64), nullable=False),
    sa.Column('user_id', sa.Integer(), nullable=False),
    sa.Column('csrf_token', sa.String(length=64), nullable=False),
    sa.Column('created_at', _TZ, nullable=False),
    sa.Column('expires_at', _TZ, nullable=False),
    sa.Column('last_seen_at', _TZ, nullable=False),
    sa.ForeignKeyConstraint(['user_id'], ['users.id'], name=op.f('fk_sessions_user_id_users'),
                            ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_sessions')),
    sa.UniqueConstraint('token_hash', name=op.f('uq_sessions_token_hash')),
    sqlite_autoincrement=True,
    )
    op.create_index(op.f('ix_sessions_user_id'), 'sessions', ['user_id'])
    op.create_table('signin_links',
    sa.Column('token_hash', sa.String(length=64), nullable=False),
    sa.Column('user_id', sa.Integer(), nullable=False),
    sa.Column('created_at', _TZ, nullable=False),
    sa.Column('expires_at', _TZ, nullable=False),
    sa.Column('used_at', _TZ, nullable=True),
    sa.ForeignKeyConstraint(['user_id'], ['users.id'],
                            name=op.f('fk_signin_links_user_id_users'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('token_hash', name=op.f('pk_signin_links')),
    )
    op.create_index(op.f('ix_signin_links_user_id'), 'signin_links', ['user_id'])
    op.create_table('api_keys',
    sa.Column('id', sa.String(length=32), nullable=False),
    sa.Column('user_id', sa.Integer(), nullable=False),
    sa.Column('organisation_id', sa.Integer(), nullable=False),
    sa.Column('scope', sa.String(length=16), nullable=False),
    sa.Column('secret_hash', sa.String(length=64), nullable=False),
    sa.Column('label', sa.String(length=200), nullable=True),
    sa.Column('created_at', _TZ, nullable=False),
    sa.Column('expires_at', _TZ, nullable=True),
    sa.Column('last_used_at', _TZ, nullable=True),
    sa.Column('revoked_at', _TZ, nullable=True),
    sa.ForeignKeyConstraint(['organisation_id'], ['organisations.id'],
                            name=op.f('fk_api_keys_organisation_id_organisations')),
    sa.ForeignKeyConstraint(['user_id'], ['users.id'], name=op.f('fk_api_keys_user_id_users'),
                            ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_api_keys')),
    )
    op.create_index(op.f('ix_api_keys_organisation_id'), 'api_keys', ['organisation_id'])
    op.create_index(op.f('ix_api_keys_user_id'), 'api_keys', ['user_id'])
    op.create_table('signin_failures',
    sa.Column('id', sa.Integer(), autoincrement=True, nullable=False),
    sa.Column('bucket', sa.String(length=200), nullable=False),
    sa.Column('created_at', _TZ, nullable=False),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_signin_failures')),
    sqlite_autoincrement=True,
    )
    op.create_index('ix_signin_failures_bucket_created_at', 'signin_failures',
                    ['bucket', 'created_at'])
    op.create_table('audit_log',
    sa.Column('id', sa.Integer(), autoincrement=True, nullable=False),
    sa.Column('organisation_id', sa.Integer(), nullable=True),
    sa.Column('user_id', sa.Integer(), nullable=True),
    sa.Column('actor', sa.String(length=400), nullable=False),
    sa.Column('action', sa.String(length=40), nullable=False),
    sa.Column('target', sa.String(length=200), nullable=True),
    sa.Column('detail', sa.JSON(), nullable=True),
    sa.Column('client_addr', sa.String(length=64), nullable=True),
    sa.Column('created_at', _TZ, nullable=False),
    sa.ForeignKeyConstraint(['organisation_id'], ['organisations.id'],
                            name=op.f('fk_audit_log_organisation_id_organisations')),
    sa.ForeignKeyConstraint(['user_id'], ['users.id'], name=op.f('fk_audit_log_user_id_users'),
                            ondelete='SET NULL'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_audit_log')),
    sqlite_autoincrement=True,
    )
    op.create_index('ix_audit_log_organisation_id_id', 'audit_log', ['organisation_id', 'id'])

    bind = op.get_bind()
    organisations = sa.table('organisations', sa.column('id', sa.Integer),
                             sa.column('name', sa.String), sa.column('created_at', _TZ))
    bind.execute(organisations.insert().values(name='Local', created_at=datetime.now(UTC)))
    local_id = bind.execute(sa.select(organisations.c.id)
                            .where(organisations.c.name == 'Local')).scalar_one()

    sequences = _sqlite_sequences()
    for table in _OWNED:
        with op.batch_alter_table(table) as batch:
            batch.add_column(sa.Column('organisation_id', sa.Integer(), nullable=True))
            batch.add_column(sa.Column('stored_bytes', sa.BigInteger(), nullable=False,
                                       server_default='0'))
        bind.execute(sa.text(f"UPDATE {table} SET organisation_id = :org"), {"org": local_id})
    bind.execute(sa.text(f"UPDATE fleets SET stored_bytes = n_buildings * {_BYTES_PER_BUILDING}"))
    bind.execute(sa.text(f"UPDATE profiles SET stored_bytes = steps * {_BYTES_PER_STEP}"))
    bind.execute(sa.text(
        "UPDATE runs SET stored_bytes = COALESCE((SELECT length(r.hvac_on) + "
        "length(r.temp_indoor_c) + length(r.building_ids) + length(r.manifest_json) "
        "FROM run_results r WHERE r.run_id = runs.id), 0)"))
    for table in _OWNED:
        with op.batch_alter_table(table, table_kwargs={"sqlite_autoincrement": True}) as batch:
            batch.alter_column('organisation_id', existing_type=sa.Integer(), nullable=False)
            batch.alter_column('stored_bytes', existing_type=sa.BigInteger(),
                               server_default=None)
            batch.create_foreign_key(op.f(f'fk_{table}_organisation_id_organisations'),
                                     'organisations', ['organisation_id'], ['id'])
            batch.create_index(op.f(f'ix_{table}_organisation_id'), ['organisation_id'])
            if table in _KEYED:
                batch.drop_constraint(op.f(f'uq_{table}_key'), type_='unique')
                batch.create_unique_constraint(op.f(f'uq_{table}_organisation_id_key'),
                                               ['organisation_id', 'key'])
    _restore_sqlite_sequences(sequences)


def downgrade() -> None:
    sequences = _sqlite_sequences()
    for table in _OWNED:
        with op.batch_alter_table(table, table_kwargs={"sqlite_autoincrement": True}) as batch:
            if table in _KEYED:
                batch.drop_constraint(op.f(f'uq_{table}_organisation_id_key'), type_='unique')
                batch.create_unique_constraint(op.f(f'uq_{table}_key'), ['key'])
            batch.drop_index(op.f(f'ix_{table}_organisation_id'))
            batch.drop_constraint(op.f(f'fk_{table}_organisation_id_organisations'),
                                  type_='foreignkey')
            batch.drop_column('stored_bytes')
            batch.drop_column('organisation_id')
    _restore_sqlite_sequences(sequences)
    op.drop_index('ix_audit_log_organisation_id_id', table_name='audit_log')
    op.drop_table('audit_log')
    op.drop_index('ix_signin_failures_bucket_created_at', table_name='signin_failures')
    op.drop_table('signin_failures')
    op.drop_index(op.f('ix_api_keys_user_id'), table_name='api_keys')
    op.drop_index(op.f('ix_api_keys_organisation_id'), table_name='api_keys')
    op.drop_table('api_keys')
    op.drop_index(op.f('ix_signin_links_user_id'), table_name='signin_links')
    op.drop_table('signin_links')
    op.drop_index(op.f('ix_sessions_user_id'), table_name='sessions')
    op.drop_table('sessions')
    op.drop_index(op.f('ix_users_organisation_id'), table_name='users')
    op.drop_table('users')
    op.drop_table('organisations')
