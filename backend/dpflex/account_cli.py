"""The account commands of ``dpflex``: ``users create``, ``keys create``, ``keys revoke``,
``orgs set-budget``, ``orgs set-compressor-defaults``, ``sources create``, ``sources list``,
``sources set``.

They work on the database of ``DPFLEX_DATABASE_URL`` directly (no server needed), so an
operator can create the first users of an organisation, or a key for a script.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

ACCOUNT_COMMANDS = ("users", "keys", "orgs", "sources")

#: the option of each PV source field (errors name the option)
SOURCE_OPTIONS = {"name": "--name", "sensitivity_kw": "--sensitivity-kw",
                  "latitude": "--location", "longitude": "--location"}


def add_account_commands(sub: Any) -> None:
    users = sub.add_parser("users", help="create users (and their organisation)",
                           description="Manage users on DPFLEX_DATABASE_URL.")
    users_sub = users.add_subparsers(dest="users_command", required=True)
    create = users_sub.add_parser(
        "create", help="create a user (and the organisation, when new)",
        description="Create a user of ORG with a role. The password is read from standard "
        "input with --password-stdin (never from the command line); without it the user "
        "has no password and can use API keys only.")
    create.add_argument("--org", required=True, help="organisation name (created when new)")
    create.add_argument("--email", required=True)
    create.add_argument("--role", required=True, choices=("admin", "operator", "viewer"))
    create.add_argument("--password-stdin", action="store_true",
                        help="read the password from the first line of standard input")
    keys = sub.add_parser("keys", help="create and revoke API keys",
                          description="Manage API keys on DPFLEX_DATABASE_URL.")
    keys_sub = keys.add_subparsers(dest="keys_command", required=True)
    kc = keys_sub.add_parser("create", help="create an API key for a user; prints the key "
                             "alone on the last line (shown once)")
    kc.add_argument("--email", required=True, help="the key's user")
    kc.add_argument("--scope", required=True, choices=("read", "operate", "admin"),
                    help="at most the user's role")
    kc.add_argument("--expires-days", type=int, help="days until it expires (default: never)")
    kc.add_argument("--label", help="what the key is for")
    kr = keys_sub.add_parser("revoke", help="revoke an API key (refused from the next "
                             "request on)")
    kr.add_argument("key_id", metavar="KEY_ID", help="the key id (dpf_<KEY_ID>_...)")
    orgs = sub.add_parser("orgs", help="an organisation's privacy budget and compressor "
                          "defaults",
                          description="Manage organisations on DPFLEX_DATABASE_URL.")
    orgs_sub = orgs.add_subparsers(dest="orgs_command", required=True)
    sb = orgs_sub.add_parser(
        "set-budget", help="set the privacy budget: epsilon per any 24-hour window that the "
        "releases of one profile's data may spend together",
        description="Set ORG's privacy budget. Until it is set nothing can be released. One "
        "release spends its epsilon per step times its steps in 24 hours (144 ten-minute "
        "steps at 0.1 spend 14.4); 'none' stops all further releases.")
    sb.add_argument("--org", required=True, help="organisation name")
    sb.add_argument("--epsilon-per-day", required=True, metavar="X",
                    help="epsilon per 24-hour window, > 0, or 'none'")
    sb.add_argument("--delta", type=float, help="delta of the budget, in (0, 1e-3]: a "
                    "window's spends are composed (PLD) at it (default: keep the current one, "
                    "1e-6 at first)")
    cd = orgs_sub.add_parser(
        "set-compressor-defaults", help="set the minimum on/off time and maximum starts per "
        "hour of every unit whose fleet row and run give none",
        description="Set ORG's compressor defaults (docs/model.md, Compressor protection): "
        "used for every unit whose fleet row gives no value, in runs whose control gives "
        "none. An option left out keeps its value; 'none' unsets it (no limit).")
    cd.add_argument("--org", required=True, help="organisation name")
    cd.add_argument("--min-on-minutes", metavar="X", help="[min], 0-240, or 'none'")
    cd.add_argument("--min-off-minutes", metavar="X", help="[min], 0-240, or 'none'")
    cd.add_argument("--max-starts-per-hour", metavar="X", help="[1/h], in [1, 60], or 'none'")
    sources = sub.add_parser(
        "sources", help="an organisation's PV sources and their sensitivity",
        description="Manage PV sources on DPFLEX_DATABASE_URL. A profile belongs to a PV "
        "source (a site, a meter, a feeder's households); its releases spend on the "
        "source's privacy ledger, against the sensitivity declared here (docs/privacy.md).")
    sources_sub = sources.add_subparsers(dest="sources_command", required=True)
    sc = sources_sub.add_parser("create", help="declare a PV source")
    sc.add_argument("--org", required=True, help="organisation name")
    sc.add_argument("--name", required=True, help="the source's name (unique in ORG)")
    sc.add_argument("--sensitivity-kw", required=True, metavar="X",
                    help="ΔQ: the most one household can change the source's PV in one step "
                    "[kW]")
    sc.add_argument("--location", metavar="LAT,LON",
                    help="latitude and longitude [degrees], e.g. 39.74,-105.18")
    sl = sources_sub.add_parser("list", help="the organisation's PV sources, one JSON "
                                "object per line")
    sl.add_argument("--org", required=True, help="organisation name")
    ss = sources_sub.add_parser(
        "set", help="change a source's sensitivity (raising it is allowed; lowering it is "
        "refused while releases exist on it)")
    ss.add_argument("--org", required=True, help="organisation name")
    ss.add_argument("--name", required=True, help="the source's name")
    ss.add_argument("--sensitivity-kw", metavar="X", help="ΔQ [kW]")
    ss.add_argument("--location", metavar="LAT,LON", help="latitude and longitude [degrees]")


def _read_password() -> str:
    line = sys.stdin.readline()
    return line.rstrip("\r\n")


def _set_budget(db: Any, args: argparse.Namespace) -> int:
    from .core.errors import InvalidParameterError, PrivacyParameterError
    from .services.audit import Actor
    from .services.releases import set_budget
    from .storage import accounts as account_repo

    text = str(args.epsilon_per_day).strip()
    try:
        epsilon = None if text.lower() == "none" else float(text)
    except ValueError as err:
        raise PrivacyParameterError("--epsilon-per-day",
                                    f"must be a number > 0 or 'none', got {text!r}") from err
    with db.read() as session:
        org = account_repo.get_organisation_by_name(session=session, name=args.org)
    if org is None:
        raise InvalidParameterError("--org", f"no organisation called {args.org!r}")
    actor = Actor(organisation_id=org.id, user_id=None,
                  name="dpflex orgs set-budget (command line)")
    row = set_budget(db, org.id, epsilon_per_day=epsilon, delta=args.delta, actor=actor)
    budget = ("not set: nothing can be released" if row.privacy_budget_epsilon_per_day is None
              else f"epsilon {row.privacy_budget_epsilon_per_day:g} per 24-hour window")
    print(f"dpflex: privacy budget of {row.name}: {budget}, delta {row.privacy_delta:g}")
    return 0


def _set_compressor_defaults(db: Any, args: argparse.Namespace) -> int:
    from .core.errors import InvalidParameterError
    from .services.audit import Actor
    from .services.compressor_defaults import set_defaults
    from .storage import accounts as account_repo

    given: dict[str, float | None] = {}
    for name in ("min_on_minutes", "min_off_minutes", "max_starts_per_hour"):
        text = getattr(args, name)
        if text is None:
            continue
        option = "--" + name.replace("_", "-")
        given[name] = None if text.strip().lower() == "none" else _number(option, text)
    if not given:
        raise InvalidParameterError("--min-on-minutes", "give at least one of "
                                    "--min-on-minutes, --min-off-minutes, "
                                    "--max-starts-per-hour")
    with db.read() as session:
        org = account_repo.get_organisation_by_name(session=session, name=args.org)
    if org is None:
        raise InvalidParameterError("--org", f"no organisation called {args.org!r}")
    actor = Actor(organisation_id=org.id, user_id=None,
                  name="dpflex orgs set-compressor-defaults (command line)")
    new = set_defaults(db, org.id, actor=actor, **given)

    def shown(value: float | None, unit: str) -> str:
        return "none" if value is None else f"{value:g} {unit}"

    print(f"dpflex: compressor defaults of {org.name}: minimum on "
          f"{shown(new.min_on_minutes, 'min')}, minimum off "
          f"{shown(new.min_off_minutes, 'min')}, maximum starts "
          f"{shown(new.max_starts_per_hour, 'per hour')}")
    return 0


def _number(option: str, text: str) -> float:
    from .core.errors import InvalidParameterError

    try:
        return float(text)
    except ValueError as err:
        raise InvalidParameterError(option, f"must be a number, got {text!r}") from err


def _location(text: str | None) -> tuple[float | None, float | None]:
    """The ``--location`` of a source (None, None: not given)."""
    from .core.errors import InvalidParameterError
    from .text import parse_location

    if text is None:
        return None, None
    try:
        return parse_location(text)
    except ValueError as err:
        raise InvalidParameterError("--location", str(err)) from err


def _sources(db: Any, args: argparse.Namespace) -> int:
    import json

    from .core.errors import ConflictError, InvalidParameterError, NotFoundError
    from .services import pv_sources as service
    from .services.audit import Actor
    from .storage import accounts as account_repo

    with db.read() as session:
        org = account_repo.get_organisation_by_name(session=session, name=args.org)
    if org is None:
        raise InvalidParameterError("--org", f"no organisation called {args.org!r}")
    actor = Actor(organisation_id=org.id, user_id=None,
                  name=f"dpflex sources {args.sources_command} (command line)")
    try:
        if args.sources_command == "list":
            for source in service.list_sources(db, org.id):
                print(json.dumps(source))
            return 0
        lat, lon = _location(args.location)
        dq = (None if args.sensitivity_kw is None
              else _number("--sensitivity-kw", args.sensitivity_kw))
        if args.sources_command == "create":
            out = service.create_source(db, actor, name=args.name, sensitivity_kw=dq,
                                        latitude=lat, longitude=lon)
            verb = "created"
        else:
            changes: dict[str, Any] = {}
            if dq is not None:
                changes["sensitivity_kw"] = dq
            if args.location is not None:
                changes.update(latitude=lat, longitude=lon)
            if not changes:
                raise InvalidParameterError("--sensitivity-kw",
                                            "give --sensitivity-kw and/or --location")
            try:
                source = service.source_by_name(db, org.id, args.name)
            except NotFoundError as err:
                raise InvalidParameterError("--name", f"{args.org} has no PV source called "
                                            f"{args.name!r}") from err
            out = service.update_source(db, actor, int(source["id"]), changes)
            verb = "changed"
    except InvalidParameterError as err:
        option = SOURCE_OPTIONS.get(err.parameter, err.parameter)
        raise InvalidParameterError(option, err.detail) from err
    except ConflictError as err:
        named = SOURCE_OPTIONS.get(err.field or "", err.field)
        raise ConflictError(f"{named}: {err.detail}" if named else err.detail,
                            field=err.field) from err
    where = ("" if out["latitude"] is None
             else f", at {out['latitude']:g},{out['longitude']:g}")
    print(f"dpflex: PV source {out['name']!r} of {args.org} {verb}: sensitivity "
          f"{out['sensitivity_kw']:g} kW{where}")
    return 0


def run_account_command(args: argparse.Namespace) -> int:
    from .config import get_settings
    from .storage.database import Database
    from .storage.schema_version import check_current

    settings = get_settings()
    db = Database.from_settings(settings)
    try:
        check_current(db.engine, settings)
        if args.command == "orgs":  # through the services, not the API
            if args.orgs_command == "set-compressor-defaults":
                return _set_compressor_defaults(db, args)
            return _set_budget(db, args)
        if args.command == "sources":
            return _sources(db, args)
        from .services import accounts
        from .services.audit import Actor

        if args.command == "users":
            password = _read_password() if args.password_stdin else None
            user, created = accounts.create_user(
                db, organisation=args.org, email=args.email, role=args.role,
                password=password, actor_name="dpflex users create (command line)")
            org_note = " (new organisation)" if created else ""
            print(f"dpflex: user {user.email} ({user.role}) of {args.org}{org_note} created"
                  f"{'' if password is not None else ', without a password'}")
            return 0
        if args.keys_command == "create":
            user = accounts.user_by_email(db, args.email)
            actor = Actor(organisation_id=user.organisation_id, user_id=None,
                          name="dpflex keys create (command line)")
            row, key = accounts.create_key(db, user_id=user.id, scope=args.scope,
                                           expires_days=args.expires_days, label=args.label,
                                           actor=actor)
            expiry = row.expires_at.isoformat() if row.expires_at else "never"
            print(f"dpflex: key {row.id} (scope {row.scope}) for {user.email}, expires "
                  f"{expiry}; it is shown once:", file=sys.stderr)
            print(key)
            return 0
        accounts.revoke_key(db, args.key_id, actor_name="dpflex keys revoke (command line)")
        print(f"dpflex: key {args.key_id} revoked")
        return 0
    finally:
        db.dispose()
