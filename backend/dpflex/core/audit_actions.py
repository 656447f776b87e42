"""What the audit log records: the actions of its entries (docs/architecture.md, Layers:
each audited change writes its entry in the change's transaction)."""

from __future__ import annotations

#: The actions the log records.
ACTIONS = (
    "sign_in",
    "sign_in_failed",
    "sign_in_link",
    "sign_out",
    "password_changed",
    "key_created",
    "key_revoked",
    "user_created",
    "user_role_changed",
    "user_deleted",
    "upload",
    "run",
    "cancel",
    "delete",
    "demo_loaded",
    "release",
    "release_revoked",
    "budget_changed",
    "pv_source_created",
    "pv_source_changed",
    "live_session_created",
    "live_session_changed",
    "live_session_deleted",
    "compressor_defaults_changed",
)
