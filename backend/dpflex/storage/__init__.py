"""Storage: the database (SQLAlchemy models, repositories taking a session, Alembic
migrations). It knows the core's types and the settings, nothing above them."""
