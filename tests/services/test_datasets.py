"""The datasets service: a fleet, profile or forecast upload is read, stored and audited
in one transaction; an upload whose parsed content is already stored names the
organisation's oldest dataset holding it, however the file was re-saved (line endings,
column order, number formatting), and different data is never named."""

from __future__ import annotations

import pytest
from sqlalchemy import select

from dpflex.core.content_digest import fleet_digest, profile_digest
from dpflex.core.errors import ConflictError, InvalidFleetError, NotFoundError
from dpflex.io.fleet_csv import read_fleet_csv
from dpflex.io.profile_csv import read_profile_csv
from dpflex.services import datasets
from dpflex.storage import runs as run_repo
from dpflex.storage.clock import utcnow
from dpflex.storage.models import AuditRow, FleetRow, ProfileRow
from service_fixtures import operator_actor as _actor
from service_support import fleet_csv, profile_csv


def _file(text: str | bytes, name: str = "homes") -> datasets.UploadedFile:
    data = text.encode() if isinstance(text, str) else text
    return datasets.UploadedFile(name=name, data=data, file_name="upload.csv")


def _resaved(csv_text: str) -> bytes:
    """The same table saved again: CRLF line endings, the columns in reverse order,
    numbers with trailing zeros or an exponent."""
    lines = [line.split(",") for line in csv_text.strip().splitlines()]

    def reformat(cell: str) -> str:
        try:
            value = float(cell)
        except ValueError:
            return cell
        text = repr(value)
        return f"{value:.17e}" if len(text) > 8 else text + "000"

    table = [list(reversed(lines[0]))]
    table += [[reformat(c) for c in reversed(cells)] for cells in lines[1:]]
    return ("\r\n".join(",".join(row) for row in table) + "\r\n").encode()


def test_a_fleet_resaved_with_crlf_and_reordered_columns_is_the_same_content(db, settings):
    actor = _actor(db)
    original = fleet_csv(4)
    resaved = _resaved(original)
    assert resaved != original.encode() and b"\r\n" in resaved
    assert fleet_digest(read_fleet_csv(resaved)) == fleet_digest(
        read_fleet_csv(original.encode()))

    first = datasets.store_fleet(db, settings, actor, _file(original))
    assert first.duplicate_of is None
    again = datasets.store_fleet(db, settings, actor, _file(resaved, "homes, re-saved"))
    assert again.duplicate_of == datasets.Duplicate(id=first.row.id, name="homes")
    assert again.row.sha256 != first.row.sha256  # not the same bytes: the same rows
    third = datasets.store_fleet(db, settings, actor, _file(original, "third"))
    assert third.duplicate_of == datasets.Duplicate(id=first.row.id, name="homes")


def test_different_fleets_and_other_organisations_are_never_named(db, settings):
    actor = _actor(db)
    original = fleet_csv(4)
    datasets.store_fleet(db, settings, actor, _file(original))
    # one value changed in the last digit: another fleet with the same size and power
    lines = original.strip().splitlines()
    cells = lines[1].split(",")
    cells[1] = repr(float(cells[1]) + 1e-9)
    changed = "\n".join([lines[0], ",".join(cells), *lines[2:]]) + "\n"
    assert datasets.store_fleet(db, settings, actor, _file(changed)).duplicate_of is None
    # the buildings in another order are other data (the order is part of a fleet)
    swapped = "\n".join([lines[0], lines[2], lines[1], *lines[3:]]) + "\n"
    assert datasets.store_fleet(db, settings, actor, _file(swapped)).duplicate_of is None
    other = _actor(db, "Other")
    assert datasets.store_fleet(db, settings, other, _file(original)).duplicate_of is None


def test_a_profile_resaved_is_the_same_content_and_another_day_is_not(db, settings):
    actor = _actor(db)
    original = profile_csv(days=1)
    resaved = _resaved(original)
    assert profile_digest(read_profile_csv(resaved)) == profile_digest(
        read_profile_csv(original.encode()))
    first = datasets.store_profile(db, settings, actor, _file(original, "july"))
    assert first.duplicate_of is None
    again = datasets.store_profile(db, settings, actor, _file(resaved, "july again"))
    assert again.duplicate_of == datasets.Duplicate(id=first.row.id, name="july")
    longer = datasets.store_profile(db, settings, actor, _file(profile_csv(days=2)))
    assert longer.duplicate_of is None


def test_an_upload_is_stored_with_its_audit_entry_or_not_at_all(db, settings, monkeypatch):
    actor = _actor(db)
    fleet = datasets.store_fleet(db, settings, actor, _file(fleet_csv(3)))
    profile = datasets.store_profile(db, settings, actor, _file(profile_csv(), "july"))
    with db.read() as session:
        entries = [(r.action, r.target, r.detail) for r in session.scalars(
            select(AuditRow).where(AuditRow.action == "upload").order_by(AuditRow.id))]
    assert entries == [
        ("upload", f"fleet {fleet.row.id}",
         {"name": "homes", "buildings": 3, "bytes": len(fleet_csv(3))}),
        ("upload", f"profile {profile.row.id}",
         {"name": "july", "steps": profile.row.steps, "bytes": len(profile_csv()),
          "pv_source_id": profile.row.pv_source_id}),
    ]

    def audit_down(*_args, **_kwargs):
        raise RuntimeError("the audit log cannot be written")

    monkeypatch.setattr(datasets, "record", audit_down)
    with pytest.raises(RuntimeError):
        datasets.store_fleet(db, settings, actor, _file(fleet_csv(5)))
    with pytest.raises(RuntimeError):
        datasets.store_profile(db, settings, actor, _file(profile_csv(days=2)))
    with db.read() as session:
        assert len(list(session.scalars(select(FleetRow)))) == 1
        assert len(list(session.scalars(select(ProfileRow)))) == 1


def test_a_bad_file_or_an_unknown_source_stores_nothing(db, settings):
    actor = _actor(db)
    with pytest.raises(InvalidFleetError):
        datasets.store_fleet(db, settings, actor, _file("building_id\nb1\n"))
    with pytest.raises(NotFoundError) as err:
        datasets.store_profile(db, settings, actor, _file(profile_csv()), pv_source_id=999)
    assert err.value.field == "pv_source_id"
    with db.read() as session:
        assert list(session.scalars(select(FleetRow))) == []
        assert list(session.scalars(select(ProfileRow))) == []


def test_forecast_upload_replace_and_delete(db, settings):
    actor = _actor(db)
    profile = datasets.store_profile(db, settings, actor, _file(profile_csv(), "july")).row
    stamps = [line.split(",")[0] for line in profile_csv().strip().splitlines()[1:]]
    text = "issued_at,timestamp,pv_kw\n" + "".join(
        f"{stamps[0]},{t},1.5\n" for t in stamps[1:4])
    row = datasets.store_forecast(db, settings, actor, profile.id, _file(text))
    assert (row.profile_id, row.rows) == (profile.id, 3)
    shorter = text.rsplit("\n", 2)[0] + "\n"
    assert datasets.store_forecast(db, settings, actor, profile.id, _file(shorter)).rows == 2
    other = _actor(db, "Other")
    with pytest.raises(NotFoundError):
        datasets.store_forecast(db, settings, other, profile.id, _file(text))
    stored = datasets.load_forecast(db, actor.organisation_id, profile.id)
    assert stored.forecast.rows == 2 and stored.first_step.isoformat() == stamps[0]
    datasets.delete_forecast(db, actor, profile.id)
    with pytest.raises(NotFoundError):
        datasets.delete_forecast(db, actor, profile.id)


def test_a_dataset_in_use_by_a_queued_run_is_not_deleted(db, settings):
    actor = _actor(db)
    fleet = datasets.store_fleet(db, settings, actor, _file(fleet_csv(3))).row
    profile = datasets.store_profile(db, settings, actor, _file(profile_csv())).row
    with db.write() as session:
        run = run_repo.create_run(session=session, fleet=fleet, profile=profile,
                                  privacy={}, control={}, accounting={}, steps=4,
                                  now=utcnow())
    with pytest.raises(ConflictError, match=f"fleet {fleet.id} is used by queued or "
                       f"running run\\(s\\) {run.id}"):
        datasets.delete_fleet(db, actor, fleet.id)
    with pytest.raises(ConflictError, match=f"profile {profile.id} is used"):
        datasets.delete_profile(db, actor, profile.id)
    with db.write() as session:
        run_repo.request_cancel(session=session, run_id=run.id, now=utcnow())
    datasets.delete_fleet(db, actor, fleet.id)
    datasets.delete_profile(db, actor, profile.id)
    with db.read() as session:
        deletes = list(session.scalars(select(AuditRow.target).where(
            AuditRow.action == "delete")))
    assert deletes == [f"fleet {fleet.id}", f"profile {profile.id}"]
    with pytest.raises(NotFoundError):
        datasets.delete_fleet(db, actor, fleet.id)


def test_datasets_are_read_by_their_organisation_only(db, settings):
    actor, other = _actor(db), _actor(db, "Other")
    text = fleet_csv(3)
    fleet = datasets.store_fleet(db, settings, actor, _file(text)).row
    profile = datasets.store_profile(db, settings, actor, _file(profile_csv(), "july")).row
    assert datasets.get_fleet(db, actor.organisation_id, fleet.id).name == "homes"
    assert fleet_digest(datasets.load_fleet(db, actor.organisation_id, fleet.id)) == \
        fleet_digest(read_fleet_csv(text.encode()))
    assert [r.id for r in datasets.list_fleets(db, actor.organisation_id, limit=10,
                                               offset=0)] == [fleet.id]
    assert datasets.get_profile(db, actor.organisation_id, profile.id).name == "july"
    assert datasets.load_profile(db, actor.organisation_id, profile.id).steps == profile.steps
    assert [r.id for r in datasets.list_profiles(db, actor.organisation_id, limit=10,
                                                 offset=0)] == [profile.id]
    with pytest.raises(NotFoundError, match="forecast of profile"):
        datasets.get_forecast(db, actor.organisation_id, profile.id)
    org = other.organisation_id
    for read in (lambda: datasets.get_fleet(db, org, fleet.id),
                 lambda: datasets.load_fleet(db, org, fleet.id),
                 lambda: datasets.get_profile(db, org, profile.id),
                 lambda: datasets.load_profile(db, org, profile.id),
                 lambda: datasets.get_forecast(db, org, profile.id),
                 lambda: datasets.load_forecast(db, org, profile.id)):
        with pytest.raises(NotFoundError):
            read()
    assert datasets.list_fleets(db, org, limit=10, offset=0) == []
    assert datasets.list_profiles(db, org, limit=10, offset=0) == []
