"""HTTP basic and digest authentication: published RFC examples and real HTTP on loopback."""

from __future__ import annotations

import time

import pytest

from assys.cameras import MjpegCamera, SnapshotCamera
from assys.cameras.auth import (
    AuthError,
    HttpAuthenticator,
    authorization_for,
    digest_response,
    parse_auth_params,
    parse_challenges,
)
from assys.sim.synthetic_frames import MovingSquare
from assys.sim.virtual_cameras import VirtualAxisCamera


def test_rfc2617_digest_example():
    # RFC 2617 section 3.5.
    assert (
        digest_response(
            username="Mufasa",
            password="Circle Of Life",
            realm="testrealm@host.com",
            method="GET",
            uri="/dir/index.html",
            nonce="dcd98b7102dd2f0e8b11d0f600bfb0c093",
            nc="00000001",
            cnonce="0a4f113b",
            qop="auth",
        )
        == "6629fae49393a05397450978507c4ef1"
    )


@pytest.mark.parametrize(
    "algorithm, expected",
    [
        ("MD5", "8ca523f5e9506fed4657c9700eebdbec"),
        ("SHA-256", "753927fa0e85d155564e2e272a28d1802ca10daf4496794697cf8db5856cb6c1"),
    ],
)
def test_rfc7616_digest_examples(algorithm, expected):
    # RFC 7616 section 3.9.1.
    assert (
        digest_response(
            username="Mufasa",
            password="Circle of Life",
            realm="http-auth@example.org",
            method="GET",
            uri="/dir/index.html",
            nonce="7ypf/xlj9XXwfDPEoM4URrv/xwf94BcCAzFZH4GiTo0v",
            nc="00000001",
            cnonce="f2/wE4q74E6zIJEtWaHKaf5wv/H5QzzpXusqGemxURZJ",
            qop="auth",
            algorithm=algorithm,
        )
        == expected
    )


def test_rfc7617_basic_example():
    challenges = parse_challenges(['Basic realm="WallyWorld"'])
    assert (
        authorization_for(challenges, username="Aladdin", password="open sesame", method="GET", uri="/")
        == "Basic QWxhZGRpbjpvcGVuIHNlc2FtZQ=="
    )


def test_challenge_parsing_and_digest_preferred():
    values = ['Basic realm="AXIS"', 'Digest realm="AXIS_ACCC", nonce="a,b\\"c", qop="auth,auth-int", algorithm=MD5']
    challenges = parse_challenges(values)
    assert [s for s, _ in challenges] == ["basic", "digest"]
    assert challenges[1][1]["nonce"] == 'a,b"c'
    header = authorization_for(challenges, username="root", password="pw", method="GET", uri="/x?y=1")
    params = parse_auth_params(header.partition(" ")[2])
    assert header.startswith("Digest ") and params["uri"] == "/x?y=1" and params["qop"] == "auth"
    expected = digest_response(
        username="root",
        password="pw",
        realm="AXIS_ACCC",
        method="GET",
        uri="/x?y=1",
        nonce='a,b"c',
        nc=params["nc"],
        cnonce=params["cnonce"],
    )
    assert params["response"] == expected
    with pytest.raises(AuthError, match="no supported"):
        authorization_for(parse_challenges(['Bearer realm="x"']), username="a", password="b", method="GET", uri="/")


def _answer(authenticator, password, uri="/a", method="GET", request_uri=None):
    challenges = parse_challenges([authenticator.challenge()])
    header = authorization_for(challenges, username="root", password=password, method=method, uri=uri)
    return authenticator.check(method, header, uri=request_uri or uri)


@pytest.mark.parametrize("scheme", ["basic", "digest"])
def test_server_accepts_only_the_right_password(scheme):
    auth = HttpAuthenticator(scheme, "root", "secret")
    assert _answer(auth, "secret") == (True, False)
    assert _answer(auth, "wrong") == (False, False)
    assert auth.check("GET", None) == (False, False)
    assert auth.check("GET", "Bearer abc") == (False, False)


def test_digest_server_refuses_replays_on_other_uris_forged_and_stale_nonces():
    auth = HttpAuthenticator("digest", "root", "secret")
    assert _answer(auth, "secret", uri="/a", request_uri="/b") == (False, False)
    forged = (
        'Digest username="root", realm="AXIS_ASSYS", nonce="Zm9vOmJhcg==", uri="/a", '
        'response="00000000000000000000000000000000"'
    )
    assert auth.check("GET", forged, uri="/a") == (False, False)
    short_lived = HttpAuthenticator("digest", "root", "secret", nonce_lifetime_s=0.05)
    challenges = parse_challenges([short_lived.challenge()])
    header = authorization_for(challenges, username="root", password="secret", method="GET", uri="/a")
    time.sleep(0.1)
    assert short_lived.check("GET", header, uri="/a") == (False, True)
    assert "stale=true" in short_lived.challenge(stale=True)


def test_bad_authenticator_config():
    with pytest.raises(ValueError, match="'basic' or 'digest'"):
        HttpAuthenticator("ntlm", "root", "x")
    with pytest.raises(ValueError, match="username"):
        HttpAuthenticator("basic", "", "x")


def _wait(predicate, timeout_s=3.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.02)
    return False


@pytest.mark.parametrize("scheme", ["basic", "digest"])
def test_stream_over_http_with_each_scheme(scheme):
    with VirtualAxisCamera(MovingSquare(), auth=scheme, username="root", password="secret") as server:
        good = MjpegCamera(server.url(), "root", "secret", timeout_s=1.0).start()
        wrong = MjpegCamera(server.url(), "root", "nope", timeout_s=1.0, backoff_max_s=0.2).start()
        anonymous = MjpegCamera(server.url(), timeout_s=1.0, backoff_max_s=0.2).start()
        try:
            assert good.wait_for_frame(timeout_s=3.0) is not None
            assert _wait(lambda: "refused the credentials" in wrong.health().last_error)
            assert _wait(lambda: "no username" in anonymous.health().last_error)
            assert wrong.latest() is None and anonymous.latest() is None
            assert server.stats()["auth_refusals"] >= 3
        finally:
            for camera in (good, wrong, anonymous):
                camera.stop()
        snapshot = SnapshotCamera(server.url("jpg"), "root", "secret").grab()
        assert snapshot.image.shape == (480, 640, 3)
        with pytest.raises(AuthError):
            SnapshotCamera(server.url("jpg"), "root", "nope").grab()
