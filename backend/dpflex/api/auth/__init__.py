"""Who is calling: browser sessions (cookie + CSRF token) and API keys (Bearer), the
principal they resolve to (user, organisation, role, scope) and the checks every
``/api`` route runs (:mod:`.dependencies`)."""
