"""Services: what a request or a command does, between the API/CLI and storage.

A service takes domain values (specs, ids, an :class:`~dpflex.services.audit.Actor`),
runs its transactions and raises domain errors (``dpflex.core.errors``,
``dpflex.services.errors``); it knows nothing of HTTP (no status, no header). The
routers and the CLI call the services and translate their errors."""
