"""Services: what a request or a command does, between the API/CLI and storage.

A service takes domain values (specs, ids, an :class:`~dpflex.services.audit.Actor`),
runs its transactions and raises domain errors (``dpflex.core.errors``,
``dpflex.storage.errors``, ``dpflex.services.errors``); it knows nothing of HTTP. The
routers and the CLI call the services and translate their errors."""
