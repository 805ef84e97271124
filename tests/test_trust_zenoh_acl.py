"""The shipped secure Zenoh configs (issue 23, item 3: "authentication with Zenoh's own access control"): the router
of ``configs/zenoh-router-secure.json5`` (TLS, user and password, access control) in the test, a real service
flying through it with ``configs/zenoh-client-secure.json5`` filled in, and other sessions from the same client
config: an operator's command is taken, a dashboard reads but cannot command, and a session without the key (no
password, a wrong one, no TLS) is not connected at all. Loopback only; the certificates are made for the test
(openssl) and live in its tmp folder.

At 2e0221c there were no such configs: any local session could command a service started with --accept-commands.
"""

from __future__ import annotations

import json
import shutil
import socket
import subprocess
import time

import pytest

from service_procs import ROOT, Proc, free_port, wait_for

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl is needed to make the test's keys")

ENTERED = "armed and in OFFBOARD"
PASSWORDS = {"router": "r0uter-pass", "vehicle1": "veh1cle-pass", "operator": "0perator-pass",
             "dashboard": "dashb0ard-pass"}


def _keys(tmp) -> dict:
    """A CA and the router's certificate for 127.0.0.1, as docs/zenoh-security.md makes them; the credentials."""
    d = tmp / "zenoh-keys"
    d.mkdir()

    def run(*args):
        subprocess.run(["openssl", *args], cwd=d, check=True, capture_output=True, timeout=60)
    run("req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes", "-keyout", "ca.key",
        "-out", "ca.pem", "-days", "2", "-subj", "/CN=ssnn-appc test CA")
    run("req", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes", "-keyout", "router.key",
        "-out", "router.csr", "-subj", "/CN=router")
    (d / "san.cnf").write_text("subjectAltName=IP:127.0.0.1\n")
    run("x509", "-req", "-in", "router.csr", "-CA", "ca.pem", "-CAkey", "ca.key", "-CAcreateserial", "-out",
        "router.pem", "-days", "2", "-extfile", "san.cnf")
    creds = d / "credentials.txt"
    creds.write_text("".join(f"{u}:{p}\n" for u, p in PASSWORDS.items() if u != "router"))
    creds.chmod(0o600)
    return {"ca": str(d / "ca.pem"), "key": str(d / "router.key"), "cert": str(d / "router.pem"),
            "creds": str(creds)}


def _config(name: str, overrides: dict):
    import zenoh

    cfg = zenoh.Config.from_json5((ROOT / "configs" / name).read_text())
    for key, value in overrides.items():
        cfg.insert_json5(key, json.dumps(value))
    return cfg


def _client(keys: dict, port: int, user: str | None, password: str | None = None, tls: bool = True):
    over = {"connect/endpoints": [f"{'tls' if tls else 'tcp'}/127.0.0.1:{port}"],
            "transport/link/tls/root_ca_certificate": keys["ca"]}
    cfg = _config("zenoh-client-secure.json5", over)
    if user is None:
        cfg.insert_json5("transport/auth/usrpwd", "{}")
    else:
        cfg.insert_json5("transport/auth/usrpwd/user", json.dumps(user))
        cfg.insert_json5("transport/auth/usrpwd/password", json.dumps(password if password is not None
                                                                       else PASSWORDS[user]))
    return cfg


def _opens(cfg) -> bool:
    import zenoh

    try:
        s = zenoh.open(cfg)
    except Exception:  # zenoh's ZError: the router refused the session
        return False
    s.close()
    return True


def _get(session, key: str, payload: bytes | None = None) -> list:
    kw = {} if payload is None else {"payload": payload}
    return [json.loads(r.ok.payload.to_bytes()) if r.ok is not None else "error"
            for r in session.get(key, timeout=3.0, **kw)]


def test_the_secure_configs_let_an_operator_command_and_refuse_everyone_else(tmp_path):
    import zenoh

    keys = _keys(tmp_path)
    tcp = free_port(socket.SOCK_STREAM)
    router = zenoh.open(_config("zenoh-router-secure.json5", {
        "listen/endpoints": [f"tls/127.0.0.1:{tcp}"], "transport/link/tls/root_ca_certificate": keys["ca"],
        "transport/link/tls/listen_private_key": keys["key"], "transport/link/tls/listen_certificate": keys["cert"],
        "transport/auth/usrpwd/password": PASSWORDS["router"], "transport/auth/usrpwd/dictionary_file": keys["creds"]}))
    service_cfg = tmp_path / "service-zenoh.json5"
    service_cfg.write_text(str(_client(keys, tcp, "vehicle1")))
    service_cfg.chmod(0o600)
    sessions = []
    try:
        args = ["--sim", "--lockstep", "--udp", free_port(), "--output", "torque", "--mission", "hover",
                "--duration", 10, "--out", tmp_path / "run", "--zenoh-config", service_cfg, "--vehicle", "uav1",
                "--accept-commands", "--sim-args=--delay-ms 0.5"]
        with Proc("offboard", args, tmp_path, "service", timeout_s=300) as svc:
            assert wait_for(lambda: ENTERED in svc.stderr or svc.proc.poll() is not None, 120.0), svc.stderr
            assert svc.proc.poll() is None, svc.stderr[-3000:]
            refused = {"no password": _opens(_client(keys, tcp, None)),
                       "wrong password": _opens(_client(keys, tcp, "operator", "guess")),
                       "unknown user": _opens(_client(keys, tcp, "mallory", "x" * 12)),
                       "no TLS": _opens(_client(keys, tcp, "operator", tls=False))}
            dashboard = zenoh.open(_client(keys, tcp, "dashboard"))
            operator = zenoh.open(_client(keys, tcp, "operator"))
            sessions += [dashboard, operator]
            time.sleep(0.5)
            config = _get(dashboard, "ssnn_appc/uav1/config")
            denied = _get(dashboard, "ssnn_appc/uav1/cmd/abort", b"{}")
            goto = _get(operator, "ssnn_appc/uav1/cmd/goto", json.dumps({"position_m": [1.0, 0.0, 2.5]}).encode())
            code = svc.wait()
    finally:
        for s in sessions:
            s.close()
        router.close()
    assert refused == dict.fromkeys(refused, False), f"sessions without the key were connected: {refused}"
    assert len(config) == 1 and isinstance(config[0], dict) and "service" in config[0], "a dashboard reads"
    assert denied == [], f"a dashboard's command reached the service: {denied}"
    assert goto == [{"command": "goto", "accepted": True}], goto
    assert code == 0, svc.stderr[-3000:]
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["sim_s"] == pytest.approx(10.0, abs=0.01) and s["commands"]["received"] == 1, s["commands"]
