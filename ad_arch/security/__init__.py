"""The secure profile: TLS with mTLS, user/password authentication and access control.

    certs        a development CA and the certificates it issues (``cryptography``)
    acl          the router's access-control rules, one policy per role
    limits       size limits on control requests: the router's filter and a server-side check
    profile      SecurityProfile and write_profile: every file of ``ad certs DIR``
    cli          ``ad certs`` (add_certs_arguments, cmd_certs)
    diagnostics  hints for refusals that look like absences
    testing      secure_system: a test System under the profile

Nothing is imported here, so ``limits`` and ``diagnostics`` stay importable by the servers and
``open_session`` without loading the certificate machinery. See docs/security.md.
"""
