"""Error hints for the secure profile, where a refusal looks like an absence.

A refused TLS or user/password handshake makes ``zenoh.open`` fail exactly as an unreachable
router does, and a query the access control drops gets no reply, exactly as a query nobody
serves. These hints name the secure-profile causes next to the usual ones.
"""

from __future__ import annotations

import json

import zenoh

ACCESS_DENIED_HINT = ("if access control is on (secure profile), the router may also have dropped the request: "
                      "check this process's role and the rules in docs/security.md")


def _setting(config: zenoh.Config, key: str) -> object:
    try:
        return json.loads(config.get_json(key))
    except zenoh.ZError:  # an unknown key in this zenoh version: the setting is simply absent
        return None


def open_failure_hint(config_file: str | None) -> str:
    """What to check when ``zenoh.open`` failed with ``config_file``; empty without TLS or auth in it."""
    if not config_file:
        return ""
    try:
        config = zenoh.Config.from_file(config_file)
    except zenoh.ZError:  # the caller reports the unreadable file itself
        return ""
    uses_tls = bool(_setting(config, "transport/link/tls/root_ca_certificate"))
    user = _setting(config, "transport/auth/usrpwd/user")
    if not uses_tls and not user:
        return ""
    checks = []
    if uses_tls:
        checks.append("the endpoint is tls/HOST:PORT with a HOST named in the router's certificate, and this "
                      "process's certificate is signed by the router's CA (root_ca_certificate)")
    if user:
        checks.append(f"user {user!r} and its password are in the router's dictionary (usrpwd.txt)")
    return (f" {config_file} turns on the secure profile, where refused credentials look like an unreachable "
            f"router: check that {'; and that '.join(checks)}. Regenerate the files with `ad certs DIR` if in doubt.")
