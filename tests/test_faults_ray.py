"""Faults injected into real `boss bootstrap` runs on Ray (tiny budgets, random chaining, no
LLM, so each takes about a minute on 2 cores): a rollout worker SIGKILLed by its PID mid-run is
restarted and the run completes its budget; a driver SIGKILLed mid-run is resumed to the total
budget without changing a file the first attempt wrote; SIGTERM stops gracefully with a
checkpoint and finished logs. Every run ends with `boss episodes verify`."""

import hashlib
import ipaddress
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import support
from support import FAST_RUN, run_flags

from boss.app.soak import processes
from boss.episode_log import read_episodes

ROOT = Path(__file__).resolve().parents[1]


# a run a fault is injected into: its workers must still be running once episodes are logged
# and a periodic checkpoint is written, on a busy machine or an idle one (600 steps took about
# a minute on a busy 2-core machine and 7 s on the same machine idle, where the run had ended
# before its first periodic checkpoint, so there was no worker left to kill)
MID_RUN_STEPS = 1500
MID_RUN = run_flags(checkpoint_every_s=1)


def _start(checkpoint, run, steps, *extra, flags=FAST_RUN):
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "PYTHONPATH": f"{ROOT / 'src'}:{ROOT}"}
    return subprocess.Popen(
        [sys.executable, "-m", "boss.app.cli", "bootstrap", "household", "--checkpoint",
         str(checkpoint), "--out", str(run), "--num-env-steps", str(steps), *flags, *extra],
        cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True)


def _wait_for_episodes(run: Path, proc, n: int, timeout_s: float = 240) -> list[dict]:
    deadline = time.time() + timeout_s
    while time.time() < deadline:
        if proc.poll() is not None:
            raise AssertionError(f"the run ended early: {proc.stderr.read()[-2000:]}")
        episodes = read_episodes(run) if (run / "episodes").exists() else []
        if len(episodes) >= n and (run / "checkpoints" / "latest.pt").exists():
            return episodes
        time.sleep(0.5)
    raise AssertionError(f"fewer than {n} episodes after {timeout_s} s")


def _finish(proc, timeout_s: float = 300) -> tuple[int, str]:
    try:
        _, stderr = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        raise
    return proc.returncode, stderr


def _reap(pids: list[int], timeout_s: float = 20) -> None:
    """Wait for the crashed driver's Ray processes to die with it; kill what outlives it."""
    deadline = time.time() + timeout_s
    while time.time() < deadline and any(Path(f"/proc/{p}").exists() for p in pids):
        time.sleep(0.5)
    for pid in pids:
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass


def _signal_mid_run(checkpoint, run: Path, actor: str, sig: int, episodes: int, *extra
                    ) -> tuple[int, str, list[int]]:
    """Start a MID_RUN_STEPS run, wait for ``episodes`` logged episodes and a checkpoint, send
    ``sig`` to the first process whose command line names ``actor``, let the run end; returns
    its exit status, its stderr and the matching processes found."""
    proc = _start(checkpoint, run, MID_RUN_STEPS, *extra, flags=MID_RUN)
    try:
        _wait_for_episodes(run, proc, episodes)
        found = [pid for pid, cmd in processes(proc.pid) if actor in cmd]
        assert found, processes(proc.pid)
        os.kill(found[0], sig)
        code, stderr = _finish(proc)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    return code, stderr, found


def _verify(run: Path) -> dict:
    checked = support.boss("episodes", "verify", str(run), "--json")
    assert checked.returncode == 0, checked.stdout + checked.stderr
    return json.loads(checked.stdout)


def _hashes(run: Path) -> dict[str, str]:
    """Every file of the run but its current state (checkpoint, summary, final library)."""
    state = {"summary.json", "library.json"}
    return {str(p.relative_to(run)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in run.rglob("*") if p.is_file() and p.name not in state
            and "checkpoints" not in p.parts}


@pytest.mark.slow  # ~1 min
def test_a_rollout_worker_killed_mid_run_is_restarted_and_the_run_completes(
        household_checkpoint, tmp_path):
    run = tmp_path / "run"
    code, stderr, workers = _signal_mid_run(household_checkpoint, run, "ray::RolloutWorker",
                                            signal.SIGKILL, 3)
    assert len(workers) == 2, workers
    assert code == 0, stderr[-3000:]
    assert "restarting it" in stderr
    summary = json.loads((run / "summary.json").read_text())
    assert summary["status"] == "complete" and summary["worker_restarts"] == 1
    assert summary["episodes_lost_in_progress"] == 2  # the killed worker's two households
    # the budget counts stored steps: each worker's share minus what was unfinished
    assert summary["env_steps_in_finished_episodes"] >= MID_RUN_STEPS - 4 * 2 * 20 * 3
    incarnations = {(e["worker_id"], e["incarnation"]) for e in read_episodes(run)}
    assert {w for w, _ in incarnations} == {0, 1}
    assert {i for _, i in incarnations} == {0, 1}, incarnations  # the restarted one logged
    result = _verify(run)
    assert result["episodes_stored"] == summary["episodes"] == result["episodes_logged"]


@pytest.mark.slow  # ~1 min
def test_a_worker_failing_again_and_again_stops_the_run_with_one_line_and_a_checkpoint(
        household_checkpoint, tmp_path):
    run = tmp_path / "run"
    proc = _start(household_checkpoint, run, MID_RUN_STEPS, "--max-worker-restarts", "1",
                  flags=MID_RUN)
    try:
        _wait_for_episodes(run, proc, 2)
        first = {pid for pid, cmd in processes(proc.pid) if "ray::RolloutWorker" in cmd}
        os.kill(min(first), signal.SIGKILL)
        deadline = time.time() + 120
        while not (again := {pid for pid, cmd in processes(proc.pid)
                             if "ray::RolloutWorker" in cmd} - first):
            assert time.time() < deadline and proc.poll() is None, "no restarted worker"
            time.sleep(0.2)
        os.kill(again.pop(), signal.SIGKILL)  # before it stores anything: 2 failures in a row
        code, stderr = _finish(proc)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert code != 0
    errors = [line for line in stderr.splitlines() if line.startswith("boss: error:")]
    assert len(errors) == 1 and "failed 2 times in a row" in errors[0], stderr[-3000:]
    assert "Traceback" not in stderr
    assert (run / "checkpoints" / "latest.pt").exists()


@pytest.mark.slow  # ~1 min
def test_a_hung_worker_is_killed_by_the_watchdog_and_restarted(household_checkpoint, tmp_path):
    run = tmp_path / "run"
    # SIGSTOP: alive, but never stores another episode
    code, stderr, _ = _signal_mid_run(household_checkpoint, run, "ray::RolloutWorker",
                                      signal.SIGSTOP,
                                      3, "--worker-stall-timeout-s", "8")
    assert code == 0, stderr[-3000:]
    assert "killing it as hung" in stderr
    summary = json.loads((run / "summary.json").read_text())
    assert summary["workers_hung"] == 1 and summary["worker_restarts"] == 1
    _verify(run)


@pytest.mark.slow  # ~1 min
def test_a_learner_killed_mid_run_comes_back_from_its_checkpoint_and_the_run_completes(
        household_checkpoint, tmp_path):
    run = tmp_path / "run"
    code, stderr, learners = _signal_mid_run(household_checkpoint, run, "ray::OnlineLearner",
                                             signal.SIGKILL, 4)
    assert len(learners) == 1, learners
    assert code == 0, stderr[-3000:]
    summary = json.loads((run / "summary.json").read_text())
    assert summary["learner_restarts"] == 1 and summary["worker_restarts"] == 0
    assert summary["env_steps_in_finished_episodes"] >= MID_RUN_STEPS - 2 * 2 * 20 * 3
    result = _verify(run)  # every logged episode stored once, counters agree
    assert result["episodes_stored"] == result["episodes_logged"] == summary["episodes"]


@pytest.mark.slow  # ~1.5 min
def test_a_learner_rank_killed_mid_run_restarts_the_group_from_its_checkpoint(
        household_checkpoint, tmp_path):
    """--num-learners 2: rank 1 (a LearnerPeer) SIGKILLed; rank 0 leaves its process, Ray
    restarts it from the run's checkpoint with a new group, and the budget completes."""
    run = tmp_path / "run"
    code, stderr, peers = _signal_mid_run(household_checkpoint, run, "ray::LearnerPeer",
                                          signal.SIGKILL, 4, "--num-learners", "2")
    assert len(peers) == 1, peers
    assert code == 0, stderr[-3000:]
    summary = json.loads((run / "summary.json").read_text())
    assert summary["learner_restarts"] == 1 and summary["worker_restarts"] == 0
    assert summary["num_learners"] == 2
    assert summary["env_steps_in_finished_episodes"] >= MID_RUN_STEPS - 2 * 2 * 20 * 3
    result = _verify(run)
    assert result["episodes_stored"] == result["episodes_logged"] == summary["episodes"]


@pytest.mark.slow  # ~1.5 min
def test_a_killed_driver_resumes_to_the_total_budget_without_changing_earlier_files(
        boss, household_checkpoint, tmp_path):
    run = tmp_path / "run"
    proc = _start(household_checkpoint, run, MID_RUN_STEPS, flags=MID_RUN)
    try:
        _wait_for_episodes(run, proc, 6)
        time.sleep(1.5)  # past a periodic checkpoint, so some episodes are only in the logs
        ray_processes = [pid for pid, _ in processes(proc.pid)]
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    _reap(ray_processes)
    before = _hashes(run)
    assert any(name.startswith("episodes/") for name in before)
    resumed = boss("bootstrap", "household", "--checkpoint", str(household_checkpoint), "--out",
                   str(run),
                   "--num-env-steps", str(MID_RUN_STEPS), "--resume", *MID_RUN, timeout=600)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    after = _hashes(run)
    assert {k: after.get(k) for k in before} == before  # nothing the crashed attempt wrote changed
    summary = json.loads((run / "summary.json").read_text())
    assert summary["attempt"] == 1 and summary["status"] == "complete"
    assert summary["env_steps_in_finished_episodes"] >= MID_RUN_STEPS - 2 * 2 * 20 * 3
    assert summary["env_steps_stored_before"] > 0
    assert (run / "config-attempt01.json").exists()
    result = _verify(run)
    assert result["episodes_stored"] == result["episodes_logged"]
    # a job retry of the finished run: nothing more runs, nothing changes
    stored = result["episodes_stored"]
    again = boss("bootstrap", "household", "--checkpoint", str(household_checkpoint), "--out",
                 str(run),
                 "--num-env-steps", str(MID_RUN_STEPS), "--resume-auto", *MID_RUN,
                 timeout=600)
    assert again.returncode == 0, again.stderr[-3000:]
    assert _verify(run)["episodes_stored"] == stored
    assert json.loads((run / "summary.json").read_text())["env_steps"] == 0


@pytest.mark.slow  # ~1 min
def test_a_run_killed_before_its_first_checkpoint_resumes_from_its_logs(
        boss, household_checkpoint, tmp_path):
    """The driver SIGKILLed once episodes are logged but before any checkpoint: starting
    afresh in that directory is refused (those episodes would never be stored); --resume
    starts from the pretrained policy and stores them first, and so does --resume-auto (how
    `boss report` continues a cell)."""
    run = tmp_path / "run"
    flags = run_flags(checkpoint_every_s=600)
    proc = _start(household_checkpoint, run, MID_RUN_STEPS, flags=flags)
    try:
        deadline = time.time() + 240
        while time.time() < deadline and not (
                (run / "episodes").exists() and len(read_episodes(run)) >= 4):
            assert proc.poll() is None, proc.stderr.read()[-2000:]
            time.sleep(0.5)
        assert not (run / "checkpoints" / "latest.pt").exists()
        ray_processes = [pid for pid, _ in processes(proc.pid)]
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    _reap(ray_processes)
    logged = {e["episode_id"] for e in read_episodes(run)}
    command = ["bootstrap", "household", "--checkpoint", str(household_checkpoint), "--out",
               str(run), "--num-env-steps", str(MID_RUN_STEPS), *flags]
    fresh = boss(*command)
    assert fresh.returncode == 1 and "pass --resume to store them" in fresh.stderr
    resumed = boss(*command, "--resume-auto", timeout=600)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    summary = json.loads((run / "summary.json").read_text())
    assert summary["attempt"] == 1 and summary["episodes_recovered_from_logs"] >= len(logged)
    result = _verify(run)
    assert result["episodes_stored"] == result["episodes_logged"] > len(logged)


@pytest.mark.slow  # ~1 min
def test_sigterm_stops_gracefully_and_the_run_resumes(boss, household_checkpoint, tmp_path):
    run = tmp_path / "run"
    proc = _start(household_checkpoint, run, 4000)
    try:
        _wait_for_episodes(run, proc, 3)
        os.kill(proc.pid, signal.SIGTERM)
        code, stderr = _finish(proc, timeout_s=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert code == 130, stderr[-3000:]
    assert "continue with --resume" in stderr
    summary = json.loads((run / "summary.json").read_text())
    assert summary["status"] == "interrupted"
    assert summary["env_steps_in_finished_episodes"] < 4000
    result = _verify(run)
    assert result["files_cut_short"] == []  # the workers finished their files
    assert result["episodes_stored"] == result["episodes_logged"]  # and drained to the learner
    resumed = boss("bootstrap", "household", "--checkpoint", str(household_checkpoint), "--out",
                   str(run),
                   "--num-env-steps", str(summary["env_steps_in_finished_episodes"] + 200),
                   "--resume", *FAST_RUN, timeout=600)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert json.loads((run / "summary.json").read_text())["status"] == "complete"
    _verify(run)


@pytest.mark.slow  # ~1 min
def test_a_dead_llm_stops_the_run_with_one_line_instead_of_random_chaining(
        boss, household_checkpoint, tmp_path):
    run = tmp_path / "run"
    # the LLM is asked only after a first skill succeeds, which the barely trained policy
    # rarely manages: long primitive budgets and a breaker at 2 make the stop certain
    flags = [f for f in FAST_RUN if f not in ("--next-skill", "random", "--no-llm")]
    dead = boss("bootstrap", "household", "--checkpoint", str(household_checkpoint), "--out",
                str(run),
                "--num-env-steps", "20000", *flags, "--max-steps-per-primitive", "60",
                "--llm.server-url", "http://127.0.0.1:9/v1",
                "--llm-max-consecutive-failures", "2", timeout=600)
    assert dead.returncode == 1, dead.stderr[-2000:]
    last = dead.stderr.strip().splitlines()[-1]
    assert last.startswith("boss: error: the LLM failed 2 calls in a row"), dead.stderr[-2000:]
    assert "resume with --resume" in last and "checkpoint was written" in last
    assert (run / "checkpoints" / "latest.pt").exists()


@pytest.mark.slow
def test_node_loss_workers_come_back_where_there_is_capacity(household_checkpoint, tmp_path):
    """Head (the driver and the learner) + 2 nodes of one CPU each, one rollout worker on
    each: a node is removed mid-run, its worker has nowhere to go until a node is added, then
    comes back there and the run completes. (`ray.cluster_utils.Cluster`: every node runs on
    this machine, so they share its disk, which the run checks.)"""
    import ray
    from ray.cluster_utils import Cluster
    from ray.util.state import list_actors

    ray.shutdown()  # an earlier module's in-process run may have left its local Ray connected
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1})
    try:
        # 4,000 steps: long enough that the node goes while the run is still stepping (its
        # workers start within seconds; 800 steps could be done before the node was removed)
        nodes = [cluster.add_node(num_cpus=1) for _ in range(2)]
        cluster.wait_for_nodes()
        run = tmp_path / "run"
        env = {**os.environ, "HF_HUB_OFFLINE": "1", "PYTHONPATH": f"{ROOT / 'src'}:{ROOT}"}
        proc = subprocess.Popen(
            [sys.executable, "-m", "boss.app.cli", "bootstrap", "household",
             "--checkpoint", str(household_checkpoint), "--out", str(run),
             "--num-env-steps", "4000", *FAST_RUN, "--ray-address", cluster.address],
            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            start_new_session=True)
        try:
            _wait_for_episodes(run, proc, 3)
            ray.init(address=cluster.address, log_to_driver=False)
            placed = {a.class_name: a.node_id for a in list_actors(
                filters=[("state", "=", "ALIVE")])}
            victim = next(n for n in nodes if n.node_id == placed["RolloutWorker"]) \
                if placed.get("RolloutWorker") in {n.node_id for n in nodes} else nodes[0]
            cluster.remove_node(victim)
            time.sleep(10)  # the driver sees the worker die; its restart waits for a CPU
            cluster.add_node(num_cpus=1)
            code, stderr = _finish(proc, timeout_s=400)
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
    finally:
        ray.shutdown()
        cluster.shutdown()
    assert code == 0, stderr[-3000:]
    summary = json.loads((run / "summary.json").read_text())
    assert summary["worker_restarts"] >= 1 and summary["learner_restarts"] == 0
    _verify(run)


def _listening(pids: list[int]) -> list[tuple[int, str]]:
    """(pid, local address) of every listening TCP socket the processes hold."""
    inodes = {}
    for pid in pids:
        try:
            for fd in Path(f"/proc/{pid}/fd").iterdir():
                target = os.readlink(fd)
                if target.startswith("socket:["):
                    inodes[target[8:-1]] = pid
        except OSError:
            pass
    found = []
    for table, width in (("tcp", 8), ("tcp6", 32)):
        for line in Path(f"/proc/net/{table}").read_text().splitlines()[1:]:
            fields = line.split()
            if fields[3] != "0A" or fields[9] not in inodes:  # 0A: LISTEN
                continue
            address, port = fields[1].split(":")
            found.append((inodes[fields[9]], _ip(address, width), int(port, 16)))
    return found


def _ip(hex_address: str, width: int):
    raw = bytes.fromhex(hex_address)  # the kernel's byte order: 32-bit words, little-endian
    if width == 8:
        return ipaddress.IPv4Address(raw[::-1])
    return ipaddress.IPv6Address(b"".join(raw[i:i + 4][::-1] for i in range(0, 16, 4)))


def _loopback(ip) -> bool:
    return ip.is_loopback or bool(getattr(ip, "ipv4_mapped", None) and ip.ipv4_mapped.is_loopback)


@pytest.mark.slow  # ~35 s
def test_a_local_run_listens_on_loopback_only(household_checkpoint, tmp_path):
    run = tmp_path / "run"
    proc = _start(household_checkpoint, run, 4000)
    try:
        _wait_for_episodes(run, proc, 2)
        sockets = _listening([proc.pid, *(pid for pid, _ in processes(proc.pid))])
        os.kill(proc.pid, signal.SIGTERM)
        _finish(proc, timeout_s=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert len(sockets) >= 3, sockets  # GCS, raylet, workers' gRPC servers at least
    exposed = [(pid, str(ip), port) for pid, ip, port in sockets if not _loopback(ip)]
    assert exposed == [], exposed


def test_a_run_without_ray_authentication_is_refused(household_checkpoint, tmp_path):
    env = {**os.environ, "RAY_AUTH_MODE": "disabled"}
    refused = subprocess.run(
        [sys.executable, "-m", "boss.app.cli", "bootstrap", "household", "--checkpoint",
         str(household_checkpoint), "--out", str(tmp_path / "r"), *FAST_RUN], cwd=ROOT, env=env,
        capture_output=True, text=True, timeout=120)
    assert refused.returncode == 1 and "--allow-unauthenticated-ray" in refused.stderr
    assert len(refused.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("flags, message", [
    (["--resume", "--resume-auto"], "not both"), (["--max-worker-restarts", "-1"], ">= 0"),
    (["--num-learners", "0"], "at least 1"),
    (["--num-learners", "2", "--transport", "local"], "needs Ray")])
def test_bad_fault_settings_fail_with_one_line(boss, household_checkpoint, tmp_path, flags,
                                               message):
    bad = boss("bootstrap", "household", "--checkpoint", str(household_checkpoint), "--out",
               str(tmp_path / "r"), *flags)
    assert bad.returncode == 1 and message in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1


@pytest.fixture()
def small_disk(tmp_path):
    """A mounter of small tmpfs file systems (skips where mounting is not allowed)."""
    mounted = []

    def mount(where: Path, size: str) -> Path:
        where.mkdir(parents=True, exist_ok=True)
        done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs",
                               str(where)],
                              capture_output=True, text=True)
        if done.returncode != 0:
            pytest.skip(f"cannot mount a tmpfs here: {done.stderr.strip()}")
        mounted.append(where)
        return where

    yield mount
    for where in reversed(mounted):
        subprocess.run(["umount", "-l", str(where)], capture_output=True)


@pytest.mark.slow  # ~1 min each
@pytest.mark.parametrize("full", ["run directory", "episode logs"])
def test_a_full_disk_stops_the_run_with_one_line_and_no_half_written_file(
        household_checkpoint, tmp_path, small_disk, full):
    """The run directory on a 12 MB file system: the learner's replay dump is refused before
    it writes (through memory maps a full disk is a SIGBUS). Only the episode logs' folder
    on a 512 kB one: the rollout workers' MCAP writes fail, which no restart can mend, so the run
    stops at once. Either way one line, and no temporary or half-written file remains but
    the episode file being written, which reads as cut short."""
    run = tmp_path / "run"
    if full == "run directory":
        small_disk(run, "12m")
    else:
        small_disk(run / "episodes", "512k")  # about a hundred episodes
    proc = _start(household_checkpoint, run, 8000)
    try:
        code, stderr = _finish(proc)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    lines = [line for line in stderr.splitlines() if line.startswith("boss: error")]
    assert code == 1 and len(lines) == 1, stderr[-3000:]
    assert "the run stopped: no space to write under" in lines[0]
    assert "free some space" in lines[0]
    assert not [p for p in run.rglob(".*")], list(run.rglob(".*"))


@pytest.mark.slow  # ~5 min
def test_a_three_minute_soak_ends_with_verify_ok_and_its_kills_recorded(household_checkpoint,
                                                                         tmp_path):
    """`boss soak` on this machine: a BOSS run (packaged LLM, 2 workers, 2 LLM replicas, 2
    learner ranks) whose processes are SIGKILLed at random for 3 minutes, the driver resumed
    when it is the one killed; then the run completes and every check holds."""
    out = tmp_path / "soak"
    done = subprocess.run(
        [sys.executable, "-m", "boss.app.cli", "soak", "--minutes", "3", "--out", str(out),
         "--kill-every-s", "10", "--checkpoint", str(household_checkpoint)],
        cwd=ROOT, env={**os.environ, "HF_HUB_OFFLINE": "1",
                       "PYTHONPATH": f"{ROOT / 'src'}:{ROOT}"},
        capture_output=True, text=True, timeout=1500, start_new_session=True)
    assert done.returncode == 0, done.stdout + done.stderr[-3000:]
    report = json.loads((out / "soak.json").read_text())
    assert report["seconds"] >= 180 and report["kills_total"] >= 3, report
    assert report["verify"]["ok"] and report["episodes_lost"] == 0, report
    assert sum(report["kills"].values()) == report["kills_total"] == len(report["kill_log"])
    assert report["episodes_stored"] == report["episodes_logged"] > 0
