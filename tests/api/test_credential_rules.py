"""The credential rules without HTTP or a database: the form of API keys and tokens, what
is stored of them (SHA-256), how a secret is compared, password limits, and the scope a
request gets (the lower of the user's role and the key's scope)."""

from __future__ import annotations

import base64
import hashlib
import itertools

import pytest

from dpflex.api.auth.dependencies import check_scope
from dpflex.api.auth.errors import PermissionDeniedError
from dpflex.api.auth.principal import Principal, effective_scope, scope_allows
from dpflex.services.credentials import (
    hash_password,
    hashes_match,
    new_api_key,
    new_token,
    password_problem,
    split_api_key,
    token_hash,
    verify_password,
)

LEVEL = {"read": 1, "operate": 2, "admin": 3}
ROLE_GRANTS = {"viewer": "read", "operator": "operate", "admin": "admin"}


def _random_bytes(token: str) -> int:
    return len(base64.urlsafe_b64decode(token + "=" * (-len(token) % 4)))


def test_tokens_carry_256_random_bits_and_only_their_sha256_is_stored():
    tokens = {new_token() for _ in range(50)}
    assert len(tokens) == 50
    assert all(_random_bytes(t) == 32 for t in tokens)
    t = new_token()
    assert token_hash(t) == hashlib.sha256(t.encode()).hexdigest()
    assert token_hash(t) != t and t not in token_hash(t)


def test_an_api_key_is_dpf_id_secret_with_a_48_bit_hex_id_and_a_192_bit_secret():
    key_id, key = new_api_key()
    assert key.startswith(f"dpf_{key_id}_")
    assert len(key_id) == 12 and all(c in "0123456789abcdef" for c in key_id)
    secret = key.split("_", 2)[2]
    assert _random_bytes(secret) == 24
    assert split_api_key(key) == (key_id, secret)
    assert len({new_api_key()[1] for _ in range(50)}) == 50


def test_a_secret_matches_its_stored_hash_only():
    secret = new_token()
    stored = token_hash(secret)
    assert hashes_match(secret, stored)
    assert not hashes_match(secret + "x", stored)
    assert not hashes_match(secret, token_hash(new_token()))
    assert not hashes_match(secret, secret)  # the plain secret is not its hash


@pytest.mark.parametrize(
    "bad",
    [
        "",
        "dpf_",
        "x" * 40,
        "dpk_0123456789ab_secret",  # prefix
        "dpf_0123456789absecret",  # no separator
        "dpf_0123456789ab_",  # no secret
        "dpf_0123456789a_secret",
        "dpf_0123456789abc_secret",  # id of 11, 13 characters
        "dpf_0123456789AB_secret",
        "dpf_0123456789ag_secret",
        "dpf_XX0123456789_secret",
    ],
)
def test_malformed_api_keys_are_not_split(bad):
    assert split_api_key(bad) is None


def test_a_key_secret_may_have_up_to_200_characters():
    assert split_api_key("dpf_0123456789ab_" + "s" * 200) == ("0123456789ab", "s" * 200)
    assert split_api_key("dpf_0123456789ab_" + "s" * 201) is None
    assert split_api_key("dpf_0123456789ab_a_b") == ("0123456789ab", "a_b")


def test_passwords_have_10_to_1024_characters():
    assert password_problem("x" * 9) is not None
    assert password_problem("x" * 10) is None
    assert password_problem("x" * 1024) is None
    assert password_problem("x" * 1025) is not None


@pytest.mark.parametrize(("role", "key_scope"), itertools.product(ROLE_GRANTS, [None, *LEVEL]))
def test_a_request_gets_the_lower_of_its_users_role_and_its_keys_scope(role, key_scope):
    granted = ROLE_GRANTS[role]
    expected = granted if key_scope is None else min(granted, key_scope, key=LEVEL.get)
    assert effective_scope(role, key_scope) == expected
    for needed in LEVEL:
        assert scope_allows(expected, needed) == (LEVEL[expected] >= LEVEL[needed])


def test_a_missing_or_malformed_password_hash_never_matches():
    stored = hash_password("a long enough password")
    assert verify_password("a long enough password", stored)
    assert not verify_password("another long password", stored)
    # no password set (the first-run admin, an unknown e-mail): no password signs in
    assert not verify_password("a long enough password", None)
    assert not verify_password("", None)
    # a stored value that is not an Argon2 hash signs nobody in, not even with itself
    assert not verify_password("not-a-hash", "not-a-hash")
    assert not verify_password("x", "$argon2id$v=19$broken")


@pytest.mark.parametrize(("via", "role", "key_scope"),
                         [("session", r, None) for r in ROLE_GRANTS]
                         + [("key", r, s) for r in ROLE_GRANTS for s in LEVEL])
def test_a_route_dependency_lets_through_what_the_scope_allows_and_says_why_not(
        via, role, key_scope):
    scope = effective_scope(role, key_scope)
    who = Principal(user_id=1, email="u@example.org", role=role, organisation_id=1,
                    scope=scope, via=via, key_id="0123456789ab" if via == "key" else None)
    yours = f"key of scope '{scope}'" if via == "key" else f"role '{role}'"
    for needed, account in itertools.product(LEVEL, (False, True)):
        # the caller's own credentials: any session, a key only of scope admin
        allowed = LEVEL[scope] >= LEVEL[needed] and not (
            account and via == "key" and scope != "admin")
        if allowed:
            check_scope(who, needed, account=account)
            continue
        with pytest.raises(PermissionDeniedError) as refused:
            check_scope(who, needed, account=account)
        if account and via == "key" and scope != "admin":
            assert str(refused.value).startswith(f"a key of scope '{scope}' cannot manage "
                                                 "credentials")
        else:
            assert str(refused.value) == (f"this needs scope '{needed}'; your {yours} does "
                                          "not allow it")
