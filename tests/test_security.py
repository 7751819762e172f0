"""The secure profile: TLS with mTLS, user/password authentication and access control, end to end."""

import argparse
import json
import queue
import stat
import threading
import time

import msgpack
import pytest
import zenoh

from ad_arch.client import Client
from ad_arch.errors import ActivationRefused, ADError, ConfigError, SkillNotFound
from ad_arch.security.acl import ACL_MESSAGES, Role, role_grants
from ad_arch.security.certs import issue_certificate, make_certificate_authority
from ad_arch.security.cli import add_certs_arguments
from ad_arch.security.diagnostics import open_failure_hint
from ad_arch.security.limits import CONTROL_PAYLOAD_LIMIT, check_control_payload
from ad_arch.security.profile import SecurityProfile, write_profile
from ad_arch.security.testing import secure_system
from ad_arch.testing import ad_command
from ad_arch.zenoh_config import ZenohOptions, open_session
from schemas.control import Level, Requester, SkillState


@pytest.fixture
def secure(tmp_path):
    with secure_system(tmp_path) as running:
        yield running


def role_options(system, config_file) -> ZenohOptions:
    return ZenohOptions(mode="client", connect=(system.endpoint,), robot=system.robot, config_file=str(config_file))


def edited_config(system, role, tmp_path, edit) -> str:
    """A copy of ``role``'s generated config with ``edit`` applied to its JSON."""
    text = system.files.config(role).read_text()
    config = json.loads(text[text.index("{"):])
    edit(config)
    path = tmp_path / f"{role}-edited.json5"
    path.write_text(json.dumps(config))
    return str(path)


def wait_for_log(process, text, timeout=20.0):
    deadline = time.monotonic() + timeout
    while text not in process.log_tail(200):
        assert process.poll() is None, f"{process.name} exited with {process.returncode}:\n{process.log_tail()}"
        assert time.monotonic() < deadline, f"{text!r} not in {process.name}'s log:\n{process.log_tail()}"
        time.sleep(0.02)  # readiness-ok: polls the log with a deadline


# ---------------------------------------------------------------------------- the profile's files


def test_every_generated_config_is_valid_for_the_installed_zenoh(tmp_path):
    files = write_profile(tmp_path, SecurityProfile(robot="r1"))
    for role, path in files.configs.items():
        zenoh.Config.from_file(str(path))  # zenoh rejects unknown keys and message names
        assert stat.S_IMODE(path.stat().st_mode) == 0o600, role
        assert stat.S_IMODE(files.private_keys[role].stat().st_mode) == 0o600, role
    router = json.loads(files.config("router").read_text().split("\n", 1)[1])
    assert router["access_control"]["default_permission"] == "deny"
    assert router["transport"]["link"]["tls"]["enable_mtls"] is True
    assert router["transport"]["link"]["protocols"] == ["tls"]
    client = json.loads(files.config("watch").read_text().split("\n", 1)[1])
    assert client["transport"]["link"]["tls"]["enable_mtls"] is True  # or it never sends its certificate
    assert client["connect"]["exit_on_failure"] is True
    dictionary = dict(line.split(":", 1) for line in files.dictionary.read_text().splitlines())
    assert dictionary["watch"] == client["transport"]["auth"]["usrpwd"]["password"]


def test_rerunning_keeps_the_ca_and_new_ca_replaces_it(tmp_path):
    first = write_profile(tmp_path, SecurityProfile())
    ca = first.ca_certificate.read_bytes()
    assert write_profile(tmp_path, SecurityProfile()).ca_certificate.read_bytes() == ca
    assert write_profile(tmp_path, SecurityProfile(), new_ca=True).ca_certificate.read_bytes() != ca


def test_certs_command_writes_a_profile_with_the_given_roles(tmp_path, capsys):
    parser = argparse.ArgumentParser(prog="ad")
    add_certs_arguments(parser.add_subparsers())
    args = parser.parse_args(["certs", str(tmp_path), "--robot", "bot", "--skill", "driver", "--skill", "eye",
                              "--owner", "base=driver", "--path-prefix", "/certs"])
    assert args.handler(args) == 0
    assert "AD_ZENOH_CONFIG" in capsys.readouterr().out
    driver = json.loads((tmp_path / "config" / "driver.json5").read_text().split("\n", 1)[1])
    assert driver["transport"]["link"]["tls"]["connect_certificate"] == "/certs/certs/driver.pem"
    router = (tmp_path / "config" / "router.json5").read_text()
    assert "ad/bot/actuators/base/cmd" in router and "ad/bot/actuators/turret/cmd" not in router
    with pytest.raises(ConfigError, match="not one of the skills"):
        args = parser.parse_args(["certs", str(tmp_path), "--skill", "eye", "--owner", "base=driver"])
        args.handler(args)


def _allows(grants, flow, message, key):
    """Whether a grant's key expression includes ``key`` (a concrete key here, so intersection is inclusion)."""
    return any(g.flow == flow and message in g.messages and zenoh.KeyExpr(k).includes(zenoh.KeyExpr(key))
               for g in grants for k in g.keys)


def test_only_the_owner_may_command_and_only_the_sim_may_subscribe_to_commands():
    robot, cmd = "r1", "ad/r1/actuators/base/cmd"
    roles = [Role("approach", "skill", commands=("base",)), Role("watch", "skill"), Role("sim", "sim"),
             Role("memory", "memory"), Role("user", "user")]
    for role in roles:
        grants = role_grants(role, robot)
        assert _allows(grants, "ingress", "put", cmd) == (role.name == "approach"), role
        # A claim of an actuator it could not command would only block the owner.
        assert _allows(grants, "ingress", "query", "ad/r1/actuators/base/claim") == (role.name == "approach"), role
        assert _allows(grants, "ingress", "declare_subscriber", cmd) == (role.kind == "sim"), role
        assert _allows(grants, "egress", "put", cmd) == (role.kind == "sim"), role
        # Nobody may write into another skill's namespace or serve it.
        for message in ("put", "declare_queryable", "reply"):
            assert not _allows(grants, "ingress", message, "ad/r1/skills/tally/report") or role.name == "tally"
        for grant in grants:
            assert set(grant.messages) <= set(ACL_MESSAGES)
            assert all(k.startswith("ad/r1/") for k in grant.keys), grant


def test_a_skill_may_activate_deactivate_and_listen_only_as_itself_and_a_user_as_anyone():
    grants = {role.name: role_grants(role, "r1") for role in (Role("tally", "skill"), Role("user", "user"))}
    for op in ("activate", "deactivate", "listeners"):
        assert _allows(grants["tally"], "ingress", "query", f"ad/r1/skills/ticker/ctl/{op}/tally")
        assert not _allows(grants["tally"], "ingress", "query", f"ad/r1/skills/ticker/ctl/{op}/navigate")
        assert _allows(grants["tally"], "egress", "declare_queryable", f"ad/r1/skills/ticker/ctl/{op}/*")
        assert _allows(grants["user"], "ingress", "query", f"ad/r1/skills/ticker/ctl/{op}/navigate")
    assert _allows(grants["tally"], "ingress", "query", "ad/r1/skills/ticker/ctl/status")


def test_open_failure_hint_names_the_credentials(tmp_path):
    files = write_profile(tmp_path, SecurityProfile())
    hint = open_failure_hint(str(files.config("ticker")))
    assert "certificate" in hint and "user 'ticker'" in hint and "ad certs" in hint
    assert open_failure_hint(None) == ""


# ---------------------------------------------------------------------------- end to end


def test_protocol_demo_under_the_secure_profile(secure):
    secure.start_skill("ticker")
    secure.start_skill("tally")
    assert [s.skill for s in secure.client.list_skills()] == ["tally", "ticker"]
    handle = secure.client.activate("tally", {"target": 6, "increment": 2})
    final = handle.wait(timeout=10)
    assert final.state is SkillState.SUCCEEDED and "counted to 6" in final.detail
    assert secure.client.get("tally/seen").value == 6
    assert secure.client.status("ticker").state is SkillState.IDLE
    events: queue.Queue = queue.Queue()
    subscription = secure.client.events("ticker", events.put)
    handle = secure.client.activate("ticker", {"event_every": 2, "limit": 4})
    assert handle.wait(timeout=5).state is SkillState.SUCCEEDED
    assert [events.get(timeout=5).payload.value for _ in range(2)] == [2, 4]
    subscription.close()


def test_the_cli_works_with_the_user_config(secure):
    import subprocess

    secure.start_skill("ticker")
    env = {**__import__("os").environ, **secure.env, **secure.env_for("user")}
    result = subprocess.run(ad_command("activate", "ticker", "limit=3", "--wait", "--json"), env=env,
                            capture_output=True, text=True, timeout=60, check=False)
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout.splitlines()[-1])["state"] == "succeeded"
    # The router's own config carries client credentials too: its healthcheck `ad ping` uses them.
    ping = subprocess.run(ad_command("ping"), env={**env, **secure.env_for("router")}, capture_output=True,
                          text=True, timeout=60, check=False)
    assert ping.returncode == 0, ping.stderr


def test_a_skill_without_credentials_cannot_open_a_session(secure, tmp_path):
    no_config = secure.start("ticker-anonymous", ad_command("run", "ticker"))
    wrong_password = secure.start("ticker-wrong-password", ad_command("run", "ticker"), env={
        "AD_ZENOH_CONFIG": edited_config(secure, "ticker", tmp_path, lambda c: c["transport"]["auth"]["usrpwd"].update(
            password="not-the-password"))})
    plain_tcp = secure.start("ticker-plain", ad_command("run", "ticker"), env={
        **secure.env_for("ticker"), "AD_ZENOH_CONNECT": f"tcp/127.0.0.1:{secure.port}"})
    plain_client = secure.start("ticker-plain-client", ad_command("run", "ticker"),
                                env={"AD_ZENOH_CONNECT": f"tcp/127.0.0.1:{secure.port}"})
    for process in (no_config, wrong_password, plain_tcp, plain_client):
        assert process.wait(timeout=30) == 3, process.log_tail()  # 3: nothing answered (docs/using.md, exit statuses)
        assert "cannot open a zenoh session" in process.log_tail(), process.log_tail()
    assert secure.client.live_skills() == []


def test_a_peer_with_a_wrong_password_fails_instead_of_opening_isolated(secure, tmp_path):
    config = edited_config(secure, "ticker", tmp_path, lambda c: c["transport"]["auth"]["usrpwd"].update(password="x"))
    options = role_options(secure, config).with_overrides(mode="peer")
    started = time.monotonic()
    with pytest.raises(ConfigError, match="cannot open a zenoh session"):
        open_session(options)
    assert time.monotonic() - started < 10


def test_a_rogue_ca_certificate_is_refused(secure, tmp_path):
    rogue_ca = make_certificate_authority("rogue CA")
    issue_certificate(rogue_ca, "ticker").write(tmp_path / "rogue.pem", tmp_path / "rogue.key")
    rogue_ca.write(tmp_path / "rogue-ca.pem", tmp_path / "rogue-ca.key")

    def rogue_client_certificate(config):
        config["transport"]["link"]["tls"].update(connect_certificate=str(tmp_path / "rogue.pem"),
                                                  connect_private_key=str(tmp_path / "rogue.key"))

    def rogue_trust(config):  # the real router's certificate is then not trusted by the client
        config["transport"]["link"]["tls"]["root_ca_certificate"] = str(tmp_path / "rogue-ca.pem")

    for edit in (rogue_client_certificate, rogue_trust):
        process = secure.start(f"ticker-{edit.__name__}", ad_command("run", "ticker"),
                               env={"AD_ZENOH_CONFIG": edited_config(secure, "ticker", tmp_path, edit)})
        assert process.wait(timeout=30) == 3, process.log_tail()  # 3: nothing answered
        assert "cannot open a zenoh session" in process.log_tail()
    assert secure.client.live_skills() == []


def test_mixed_credentials_get_no_rights_and_the_not_found_message_mentions_access(secure, tmp_path):
    secure.start_skill("tally")
    # tally's certificate with ticker's user name: both valid, but no subject has that pair.
    ticker_auth = json.loads(secure.files.config("ticker").read_text().split("\n", 1)[1])["transport"]["auth"]
    config = edited_config(secure, "tally", tmp_path, lambda c: c["transport"].update(auth=ticker_auth))
    with Client.connect(role_options(secure, config), requester=Requester(name="mixed")) as mixed:
        assert mixed.live_skills() == []
        with pytest.raises(SkillNotFound, match="access may also have been denied"):
            mixed.activate("tally", {"target": 1}, timeout=1.0)
    assert secure.client.status("tally").state is SkillState.IDLE


def test_a_skill_activates_under_its_own_name_only(secure):
    secure.start_skill("ticker")
    options = role_options(secure, secure.files.config("tally"))
    with Client.connect(options, requester=Requester(name="tally", level=Level.DELIBERATIVE)) as tally:
        assert tally.activate("ticker", {"limit": 2}).wait(timeout=5).state is SkillState.SUCCEEDED
    # tally's credentials, the name of a deliberative skill: the router drops the request.
    with Client.connect(options, requester=Requester(name="navigate", level=Level.DELIBERATIVE)) as posing, \
            pytest.raises(SkillNotFound, match="access may also have been denied"):
        posing.activate("ticker", {"limit": 2}, timeout=1.0)
    status = secure.client.status("ticker")
    assert status.state is SkillState.SUCCEEDED and status.activated_by is None


def test_a_skill_that_may_not_command_a_free_actuator_is_refused_and_told_how_to_grant_it(secure):
    import sys

    sim = secure.start("sim", [sys.executable, "-m", "simulator", "--camera-hz", "0"], role="sim")
    secure.wait_alive(secure.keys.alive_sim(), sim)
    secure.start_skill("watch")  # not the turret's owner in the default profile
    with pytest.raises(ActivationRefused, match=r"ad certs --owner turret=watch"):
        secure.client.activate("watch", {}, timeout=10.0)
    assert secure.client.status("watch").state is not SkillState.ACTIVE


def test_a_non_owner_put_on_an_actuator_is_never_delivered(secure):
    cmd_key = secure.keys.actuator("base", "cmd")
    delivered: queue.Queue = queue.Queue()
    sim = open_session(role_options(secure, secure.files.config("sim")))
    sessions = [sim]
    try:
        sim.declare_subscriber(cmd_key, lambda sample: delivered.put(sample.payload.to_bytes()))
        for role in ("ticker", "watch", "orientation", "user"):
            other = open_session(role_options(secure, secure.files.config(role)))
            sessions.append(other)
            for n in range(20):  # session.put sends even with no subscriber known to the session
                other.put(cmd_key, f"{role}-{n}".encode())
            other.declare_publisher(cmd_key).put(f"{role}-publisher".encode())
            # The router handles one link's messages in order: once this answer is back, the
            # puts above were either forwarded to the sim or dropped.
            list(other.liveliness().get(secure.keys.alive_any(), timeout=2))
        owner = open_session(role_options(secure, secure.files.config("approach")))
        sessions.append(owner)
        owner.put(cmd_key, b"o" * 5000)  # beyond the router's size limit for commands: dropped
        owner.put(cmd_key, b"owner")
        assert delivered.get(timeout=10) == b"owner"
        assert delivered.empty()
        # Nor may anyone but the sim subscribe to commands: the owner's next put reaches only the sim.
        snooped: queue.Queue = queue.Queue()
        sessions[1].declare_subscriber(cmd_key, lambda sample: snooped.put(sample.payload.to_bytes()))
        list(sessions[1].liveliness().get(secure.keys.alive_any(), timeout=2))
        owner.put(cmd_key, b"owner-again")
        assert delivered.get(timeout=10) == b"owner-again"
        list(sessions[1].liveliness().get(secure.keys.alive_any(), timeout=2))
        assert snooped.empty()
    finally:
        for session in sessions:
            session.close()


def test_an_oversized_control_request_is_dropped_and_the_link_stays_up(secure):
    secure.start_skill("ticker")
    key = secure.keys.ctl("ticker", "activate", secure.client.requester.name)
    started = time.monotonic()
    replies = list(secure.client.session.get(key, payload=b"\x80" * (CONTROL_PAYLOAD_LIMIT + 1), timeout=2))
    assert replies == [] and time.monotonic() - started < 2.5
    assert secure.client.status("ticker").state is SkillState.IDLE
    handle = secure.client.activate("ticker", {"limit": 2})
    assert handle.wait(timeout=5).state is SkillState.SUCCEEDED


def test_check_control_payload_answers_an_oversized_request_with_an_error(system):
    session = system.client.session
    key = f"{system.keys.prefix}/skills/probe/ctl/activate"
    served = threading.Event()

    def on_query(query):
        if check_control_payload(query, limit=2048):
            served.set()
            query.reply(key, b"ok")

    queryable = session.declare_queryable(key, on_query)
    try:
        big = list(session.get(key, payload=b"x" * 4096, timeout=2))
        assert len(big) == 1 and big[0].err is not None
        error = msgpack.unpackb(big[0].err.payload.to_bytes())
        assert error["code"] == "too_large" and "at most 2048 bytes" in error["message"]
        assert not served.is_set()
        small = list(session.get(key, payload=b"x" * 100, timeout=2))
        assert len(small) == 1 and small[0].ok is not None
    finally:
        queryable.undeclare()


# ---------------------------------------------------------------------------- compose.secure.yaml


ROOT = __import__("pathlib").Path(__file__).resolve().parent.parent


def test_compose_secure_gives_every_service_its_role_and_tls(tmp_path):
    import yaml

    from ad_arch.launcher.compose import load_compose

    files = [ROOT / "compose.yaml", ROOT / "compose.secure.yaml"]
    base, override = (yaml.safe_load(f.read_text()) for f in files)
    assert set(override["services"]) == set(base["services"])
    certs = write_profile(tmp_path / "certs", SecurityProfile(robot="b21"))
    loaded = load_compose(files, environ={"AD_CERTS_DIR": str(certs.directory)})
    for name, service in loaded.project.services.items():
        assert service.environment["AD_ZENOH_CONFIG"] == str(certs.config(name)), name
        assert service.environment["AD_ZENOH_CONNECT"].startswith("tls/"), name
    assert "--listen tls/" in " ".join(loaded.project.services["router"].argv)
    with pytest.raises(ADError, match="AD_CERTS_DIR"):
        load_compose(files, environ={})


def test_the_protocol_demo_runs_from_compose_under_the_secure_profile(tmp_path):
    from ad_arch.security.testing import secure_compose_system

    with secure_compose_system(tmp_path, ["ticker", "tally"], project_dir=ROOT) as system:
        assert system.endpoint.startswith("tls/")
        final = system.client.activate("tally", {"target": 3}).wait(timeout=10)
        assert final.state is SkillState.SUCCEEDED


@pytest.mark.scenario
def test_the_approach_demo_runs_under_the_secure_profile(tmp_path):
    """The main job (compose.yaml's seven services, then the learned visual approach) with
    compose.secure.yaml over it: every link TLS with client certificates, passwords, the ACL."""
    from ad_arch.security.testing import secure_compose_system
    from experiments.demo import APPROACH_SERVICES
    from experiments.training.demo import run_approach_demo

    with secure_compose_system(tmp_path, APPROACH_SERVICES, project_dir=ROOT) as system:
        result = run_approach_demo(system.client, out=tmp_path / "approach.png", timeout=120.0)
    assert result.reached, result
    assert (tmp_path / "approach.png").stat().st_size > 0


def test_simulator_and_memory_serve_their_roles_under_the_secure_profile(secure, tmp_path):
    import sys

    from ad_arch.memory import MemoryClient
    from schemas import encode
    from schemas.robot import ActuatorClaim, BaseVelocityCommand, Odometry
    from simulator.remote import SimRemote

    sim = secure.start("sim", [sys.executable, "-m", "simulator", "--mode", "realtime", "--camera-hz", "0"], role="sim")
    memory = secure.start("memory", ad_command("memory", "--dir", str(tmp_path / "memory")), role="memory")
    secure.wait_alive(secure.keys.alive_sim(), sim)
    secure.wait_alive(f"{secure.keys.prefix}/alive/memory", memory)
    sessions = []
    try:
        # The owner: claims (its token backs the claim) and commands the base.
        owner = open_session(role_options(secure, secure.files.config("approach")))
        sessions.append(owner)
        token = owner.liveliness().declare_token(secure.keys.alive_skill("approach"))
        secure.wait_alive(secure.keys.alive_skill("approach"))
        driver = SimRemote(owner, secure.keys, owner="approach", liveliness_key=secure.keys.alive_skill("approach"))
        assert driver.claim("base").granted
        # A skill that may not command the free turret may not claim it either (it would hold it
        # and block the owner): the router drops the claim, and the turret stays free.
        watch = open_session(role_options(secure, secure.files.config("watch")))
        sessions.append(watch)
        claim = ActuatorClaim(owner="watch", liveliness_key=secure.keys.alive_skill("watch"))
        assert list(watch.get(secure.keys.actuator("turret", "claim"), payload=encode(claim), timeout=1)) == []
        assert SimRemote.for_client(secure.client).state("turret").owner is None
        # A skill reads sensors and uses memory; it may not call the simulator's services.
        memory_client = MemoryClient(watch, secure.keys, writer="watch")
        memory_client.store("skills/watch/probe", Odometry(stamp=0.0, x=1.0, y=2.0, theta=0.0, v=0.0, omega=0.0))
        assert memory_client.load("skills/watch/probe", Odometry).x == 1.0
        assert list(watch.get(secure.keys.sim_ctl("pause"), timeout=1)) == []
        # The user watches the robot move under the owner's commands and may call services.
        user = SimRemote.for_client(secure.client)
        assert user.info().world
        deadline = time.monotonic() + 10
        while user.latest("sensors/odometry", Odometry).v < 0.05:
            assert time.monotonic() < deadline, "the owner's commands did not move the robot"
            driver.command_base(0.1, 0.0)
            time.sleep(0.05)  # readiness-ok: the command rate, within the watchdog
        assert user.state("base").owner == "approach"

        # A non-owner's commands never reach the simulator: had they, it would report the
        # "forged" sender as not the owner (and apply those naming the owner).
        rejections: queue.Queue = queue.Queue()
        events = secure.client.subscribe("sim/events/command_rejected", lambda key, event: rejections.put(event))
        cmd_key = secure.keys.actuator("base", "cmd")
        for forged_sender in ("forged-by-watch", "approach"):
            for _ in range(10):
                watch.put(cmd_key, encode(BaseVelocityCommand(v=-0.2, omega=0.0, sender=forged_sender)))
        list(watch.liveliness().get(secure.keys.alive_any(), timeout=2))  # the router has handled them
        driver.send("base", BaseVelocityCommand(v=0.0, omega=0.0, sender="marker-from-owner"))
        first = rejections.get(timeout=10)
        assert first.payload.sender == "marker-from-owner", first
        events.undeclare()
        token.undeclare()
    finally:
        for session in sessions:
            session.close()
