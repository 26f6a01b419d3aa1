"""`ray up` / `ray submit` / `ray down` for real, with deploy/cluster.yaml: a local-provider
cluster whose head is 127.0.0.1, reached over SSH (a throwaway sshd with throwaway keys,
listening on loopback only). The config is the shipped one with the addresses filled in; only
`./install.sh` becomes a link to this checkout's venv (a fresh install takes ~8 minutes) and the
Ray ports move to free ones."""

import getpass
import json
import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from support import FAST_RUN

from boss.episode_log import read_episodes

ROOT = Path(__file__).resolve().parents[1]
SSHD = shutil.which("sshd", path="/usr/sbin:/usr/bin:/sbin")
RAY = ROOT / ".venv" / "bin" / "ray"
pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(SSHD is None or shutil.which("rsync") is None or not RAY.exists(),
                       reason="needs openssh-server, rsync and the venv's ray"),
]


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def _ssh_server(tmp: Path, remote_home: Path) -> tuple[subprocess.Popen, Path, int]:
    """An sshd on 127.0.0.1 accepting one throwaway key; its sessions get HOME=remote_home, so
    everything `ray up` installs on the "node" stays inside the test's directory."""
    for name in ("host_key", "user_key"):
        subprocess.run(["ssh-keygen", "-q", "-t", "ed25519", "-N", "", "-f", str(tmp / name)],
                       check=True)
    authorized = tmp / "authorized_keys"
    authorized.write_text(f'environment="HOME={remote_home}" '
                          f'{(tmp / "user_key.pub").read_text()}')
    authorized.chmod(0o600)
    port = _free_port()
    config = tmp / "sshd_config"
    config.write_text("\n".join([
        "ListenAddress 127.0.0.1", f"Port {port}", f"HostKey {tmp / 'host_key'}",
        f"AuthorizedKeysFile {authorized}", "PasswordAuthentication no",
        "KbdInteractiveAuthentication no", "PermitRootLogin prohibit-password",
        "PermitUserEnvironment yes", "StrictModes no", "UsePAM no",
        f"PidFile {tmp / 'sshd.pid'}", ""]))
    Path("/run/sshd").mkdir(exist_ok=True)  # sshd's privilege-separation directory
    server = subprocess.Popen([SSHD, "-D", "-e", "-f", str(config)],
                              stderr=open(tmp / "sshd.log", "w"))
    deadline = time.time() + 20
    while "listening" not in (tmp / "sshd.log").read_text():
        assert server.poll() is None and time.time() < deadline, (tmp / "sshd.log").read_text()
        time.sleep(0.1)
    return server, tmp / "user_key", port


def _cluster_config(tmp: Path, key: Path, ssh_port: int) -> Path:
    config = yaml.safe_load((ROOT / "deploy" / "cluster.yaml").read_text())
    config["cluster_name"] = f"boss-test-{os.getpid()}"
    config["provider"].update(head_ip="127.0.0.1", worker_ips=[])
    config["max_workers"] = 0
    config["auth"] = {"ssh_user": getpass.getuser(), "ssh_private_key": str(key),
                      "ssh_proxy_command": f"{sys.executable} {ROOT / 'tests' / 'ssh_relay.py'}"
                                           f" 127.0.0.1 {ssh_port}"}
    config["file_mounts"] = {"~/boss": str(ROOT)}
    assert config["setup_commands"][0] == "cd ~/boss && ./install.sh"
    config["setup_commands"][0] = f"ln -sfn {ROOT / '.venv'} ~/boss/.venv"
    gcs, dashboard = _free_port(), _free_port()
    config["head_start_ray_commands"] = [
        c.replace("--port=6379", f"--port={gcs} --node-ip-address=127.0.0.1 "
                                 f"--dashboard-port={dashboard}")
        for c in config["head_start_ray_commands"]]
    path = tmp / "cluster.yaml"
    path.write_text(yaml.safe_dump(config))
    return path


def _ray(*args: str, env: dict, timeout_s: float) -> subprocess.CompletedProcess:
    return subprocess.run([str(RAY), *args], capture_output=True, text=True, env=env,
                          timeout=timeout_s, cwd=ROOT)


def test_ray_up_submit_down_over_ssh_to_localhost(household_checkpoint, tmp_path):
    remote_home, local_home = tmp_path / "node-home", tmp_path / "home"
    remote_home.mkdir()
    local_home.mkdir()
    server, key, port = _ssh_server(tmp_path, remote_home)
    cluster = _cluster_config(tmp_path, key, port)
    env = {**os.environ, "HOME": str(local_home), "HF_HUB_OFFLINE": "1"}
    env.pop("RAY_ADDRESS", None)
    run = tmp_path / "run"  # a path the head (this machine) sees, as shared storage would be
    # one worker: the learner and a worker take this 2-core node's 2 CPUs
    try:
        up = _ray("up", "-y", "--no-config-cache", str(cluster), env=env, timeout_s=300)
        assert up.returncode == 0, (up.stdout + up.stderr)[-3000:]
        assert (remote_home / "boss" / "deploy" / "submit.py").exists()  # the rsync happened
        assert "boss/.venv/bin" in (remote_home / ".bashrc").read_text()
        # auth_mode: token: ray up made a token here (a throwaway HOME) and shipped it
        shipped = remote_home / ".ray" / "auth_token"
        assert shipped.read_text() == (local_home / ".ray" / "auth_token").read_text()
        assert shipped.stat().st_mode & 0o077 == 0
        submitted = _ray("submit", str(cluster), "deploy/submit.py", "--",
                         "--checkpoint", str(household_checkpoint), "--out", str(run),
                         "--num-env-steps", "80", *FAST_RUN, "--num-workers", "1",
                         env=env, timeout_s=400)
        assert submitted.returncode == 0, (submitted.stdout + submitted.stderr)[-3000:]
    finally:
        down = _ray("down", "-y", str(cluster), env=env, timeout_s=120)
        server.terminate()
        server.wait(timeout=20)
    assert down.returncode == 0, (down.stdout + down.stderr)[-3000:]
    summary = json.loads((run / "summary.json").read_text())
    assert summary["status"] == "complete" and summary["env_steps"] >= 80
    config = json.loads((run / "config.json").read_text())
    assert config["bootstrap"]["ray_address"] == "auto"  # it joined the cluster ray up started
    assert {e["worker_id"] for e in read_episodes(run)} == {0}
    verified = subprocess.run([str(ROOT / ".venv" / "bin" / "boss"), "episodes", "verify",
                               str(run)], capture_output=True, text=True, env=env)
    assert verified.returncode == 0, verified.stdout + verified.stderr
