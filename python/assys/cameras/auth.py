"""HTTP basic (RFC 7617) and digest (RFC 7616, qop=auth, MD5 / SHA-256) authentication.

Owns both halves: the client side (:func:`authorization_for`, used by the camera client on a 401
answer) and the server side (:class:`HttpAuthenticator`, used by the virtual cameras). AXIS
cameras offer both schemes; digest never sends the password.
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import os
import re
import time
from typing import Dict, List, Optional, Tuple

__all__ = [
    "AuthError",
    "parse_challenges",
    "parse_auth_params",
    "digest_response",
    "authorization_for",
    "HttpAuthenticator",
]

_PARAM = re.compile(r'([A-Za-z0-9_-]+)\s*=\s*("(?:[^"\\]|\\.)*"|[^,\s]*)')
_HASHES = {"MD5": hashlib.md5, "SHA-256": hashlib.sha256}


class AuthError(ValueError):
    """Credentials are missing or the server's challenge cannot be answered."""


def parse_auth_params(text: str) -> Dict[str, str]:
    """``key=value`` pairs of an auth header (quoted or token values), keys lower-cased."""
    params = {}
    for key, value in _PARAM.findall(text):
        if value.startswith('"'):
            value = re.sub(r"\\(.)", r"\1", value[1:-1])
        params[key.lower()] = value
    return params


def parse_challenges(header_values: List[str]) -> List[Tuple[str, Dict[str, str]]]:
    """Split ``WWW-Authenticate`` values into ``(scheme, params)``, scheme lower-cased.

    One challenge per header line is what cameras send; a line holding two schemes is split at
    the second scheme name.
    """
    challenges = []
    for value in header_values:
        for chunk in re.split(r",\s*(?=(?:Basic|Digest)\s)", value.strip(), flags=re.I):
            scheme, _, rest = chunk.strip().partition(" ")
            if scheme:
                challenges.append((scheme.lower(), parse_auth_params(rest)))
    return challenges


def _hex(algorithm: str, text: str) -> str:
    try:
        return _HASHES[algorithm.upper()](text.encode("utf-8")).hexdigest()
    except KeyError:
        raise AuthError(f"digest algorithm {algorithm!r} is not supported (MD5, SHA-256)") from None


def digest_response(
    *,
    username: str,
    password: str,
    realm: str,
    method: str,
    uri: str,
    nonce: str,
    nc: str = "00000001",
    cnonce: str = "",
    qop: str = "auth",
    algorithm: str = "MD5",
) -> str:
    """The ``response`` value of a digest Authorization header (RFC 7616 section 3.4.1).

    With ``qop=''`` it is the RFC 2069 form ``H(HA1:nonce:HA2)``.
    """
    ha1 = _hex(algorithm, f"{username}:{realm}:{password}")
    ha2 = _hex(algorithm, f"{method}:{uri}")
    if qop:
        return _hex(algorithm, f"{ha1}:{nonce}:{nc}:{cnonce}:{qop}:{ha2}")
    return _hex(algorithm, f"{ha1}:{nonce}:{ha2}")


def authorization_for(
    challenges: List[Tuple[str, Dict[str, str]]], *, username: str, password: str, method: str, uri: str
) -> str:
    """Authorization header value answering a server's challenges; digest preferred.

    Parameters
    ----------
    challenges : list of (str, dict)
        From :func:`parse_challenges` of the 401 answer.
    username, password : str
        Credentials.
    method, uri : str
        Request method and request-target (path with query) being authorised.

    Raises
    ------
    AuthError
        When no offered scheme is supported.
    """
    for scheme, params in challenges:
        if scheme == "digest":
            algorithm = params.get("algorithm", "MD5")
            qops = [q.strip() for q in params.get("qop", "").split(",") if q.strip()]
            if qops and "auth" not in qops:
                continue
            qop = "auth" if qops else ""
            cnonce = os.urandom(8).hex()
            response = digest_response(
                username=username,
                password=password,
                realm=params.get("realm", ""),
                method=method,
                uri=uri,
                nonce=params.get("nonce", ""),
                nc="00000001",
                cnonce=cnonce,
                qop=qop,
                algorithm=algorithm,
            )
            fields = [
                f'username="{username}"',
                f'realm="{params.get("realm", "")}"',
                f'nonce="{params.get("nonce", "")}"',
                f'uri="{uri}"',
                f"algorithm={algorithm}",
                f'response="{response}"',
            ]
            if qop:
                fields += [f"qop={qop}", "nc=00000001", f'cnonce="{cnonce}"']
            if "opaque" in params:
                fields.append(f'opaque="{params["opaque"]}"')
            return "Digest " + ", ".join(fields)
    for scheme, _ in challenges:
        if scheme == "basic":
            token = base64.b64encode(f"{username}:{password}".encode("utf-8")).decode("ascii")
            return "Basic " + token
    offered = ", ".join(s for s, _ in challenges) or "none"
    raise AuthError(f"server offers no supported authentication scheme (offered: {offered})")


def _same(a: str, b: str) -> bool:
    """Constant-time equality of two strings as UTF-8 bytes.

    ``hmac.compare_digest`` raises TypeError on ``str`` holding non-ASCII characters, which a
    client controls (user names, passwords, forged nonces); bytes compare fine.
    """
    return hmac.compare_digest(a.encode("utf-8", "surrogatepass"), b.encode("utf-8", "surrogatepass"))


class HttpAuthenticator:
    """Server-side check of basic or digest credentials.

    Parameters
    ----------
    scheme : {'basic', 'digest'}
        Scheme demanded from clients.
    username, password : str
        The one accepted account.
    realm : str
        Protection realm shown to clients.
    nonce_lifetime_s : float
        Digest nonces older than this are answered with ``stale=true``, s.
    """

    def __init__(
        self, scheme: str, username: str, password: str, realm: str = "AXIS_ASSYS", nonce_lifetime_s: float = 300.0
    ):
        scheme = scheme.lower()
        if scheme not in ("basic", "digest"):
            raise ValueError(f"auth scheme must be 'basic' or 'digest', got {scheme!r}")
        if not username:
            raise ValueError("auth needs a non-empty username")
        self.scheme = scheme
        self.username = username
        self.password = password
        self.realm = realm
        self.nonce_lifetime_s = float(nonce_lifetime_s)
        self._secret = os.urandom(16)

    def _nonce(self, issued: Optional[float] = None) -> str:
        issued = time.monotonic() if issued is None else issued
        stamp = f"{issued:.6f}"
        mac = hmac.new(self._secret, stamp.encode(), hashlib.sha256).hexdigest()[:32]
        return base64.b64encode(f"{stamp}:{mac}".encode()).decode("ascii")

    def _nonce_state(self, nonce: str) -> str:
        """'fresh', 'stale' or 'forged'."""
        try:
            stamp, mac = base64.b64decode(nonce.encode(), validate=True).decode().split(":")
            issued = float(stamp)
        except (ValueError, UnicodeDecodeError):
            return "forged"
        good = hmac.new(self._secret, stamp.encode(), hashlib.sha256).hexdigest()[:32]
        if not _same(good, mac):
            return "forged"
        return "fresh" if time.monotonic() - issued <= self.nonce_lifetime_s else "stale"

    def challenge(self, stale: bool = False) -> str:
        """``WWW-Authenticate`` header value for a 401 answer."""
        if self.scheme == "basic":
            return f'Basic realm="{self.realm}"'
        value = f'Digest realm="{self.realm}", nonce="{self._nonce()}", algorithm=MD5, qop="auth"'
        return value + (", stale=true" if stale else "")

    def check(self, method: str, authorization: Optional[str], uri: Optional[str] = None) -> Tuple[bool, bool]:
        """Verify an Authorization header.

        Parameters
        ----------
        method : str
            Request method.
        authorization : str or None
            The request's Authorization header.
        uri : str, optional
            The request-target; a digest answer computed for another URI is refused.

        Returns
        -------
        ok : bool
            True when the credentials are valid.
        stale : bool
            True when a digest answer was right but its nonce expired (client should retry).
        """
        if not authorization:
            return False, False
        scheme, _, rest = authorization.strip().partition(" ")
        scheme = scheme.lower()
        if scheme != self.scheme:
            return False, False
        if scheme == "basic":
            try:
                user, _, password = base64.b64decode(rest.strip(), validate=True).decode("utf-8").partition(":")
            except (ValueError, UnicodeDecodeError):
                return False, False
            user_ok = _same(user, self.username)  # both compared: no timing hint on which failed
            password_ok = _same(password, self.password)
            return user_ok and password_ok, False
        params = parse_auth_params(rest)
        needed = ("username", "nonce", "uri", "response")
        if any(k not in params for k in needed) or params["username"] != self.username:
            return False, False
        if uri is not None and params["uri"] != uri:
            return False, False
        state = self._nonce_state(params["nonce"])
        if state == "forged":
            return False, False
        try:
            expected = digest_response(
                username=self.username,
                password=self.password,
                realm=self.realm,
                method=method,
                uri=params["uri"],
                nonce=params["nonce"],
                nc=params.get("nc", ""),
                cnonce=params.get("cnonce", ""),
                qop=params.get("qop", ""),
                algorithm=params.get("algorithm", "MD5"),
            )
        except AuthError:
            return False, False
        if not _same(expected, params["response"].lower()):
            return False, False
        if state == "stale":
            return False, True
        return True, False
