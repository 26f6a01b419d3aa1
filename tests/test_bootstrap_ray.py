"""`boss bootstrap` end to end on Ray with tiny budgets: two rollout workers, the learner actor,
the real SmolLM2 LLM actor; weights reaching the workers; resume; `ray job submit` against a
real local cluster started with `ray start --head`."""

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from support import TEST_REPLAY_ROWS

from boss.episode_log import read_episodes

ROOT = Path(__file__).resolve().parents[1]
VENV_BIN = Path(sys.executable).parent
TINY_RUN = ["--num-workers", "2", "--envs-per-worker", "2", "--updates-per-episode", "2",
            "--warmup-episodes", "0", "--max-steps-per-primitive", "20",
            "--frame-every", "10", "--llm.model", "smollm2-135m", "--llm.num-samples", "2",
            "--checkpoint-every-s", "5", "--replay-capacity-rows", str(TEST_REPLAY_ROWS)]


@pytest.mark.slow  # ~2 min; CI runs Ray bootstrapping in the quickstart and the kitchen e2e test
def test_two_workers_through_the_cli_then_resume_and_evaluate(boss, household_checkpoint, tmp_path):
    run = tmp_path / "run"
    result = boss("bootstrap", "household", "--checkpoint", str(household_checkpoint), "--out",
                  str(run),
                  "--num-env-steps", "320", *TINY_RUN, timeout=600)
    assert result.returncode == 0, result.stderr[-2000:]
    summary = json.loads((run / "summary.json").read_text())
    assert summary["env_steps"] >= 320 and summary["episodes"] >= 4
    # the default async learner: paced at exactly --updates-per-episode updates per episode
    assert summary["learner_mode"] == "async" and summary["samples_per_insert"] == 2.0
    assert summary["updates_per_trained_episode"] == 2.0
    assert summary["updates"] > 0 and summary["llm_failures"] == 0
    for name in ("config.json", "library.json", "library_history.jsonl",
                 "checkpoints/latest.pt"):
        assert (run / name).exists(), name
    assert list((run / "tensorboard").iterdir())
    episodes = read_episodes(run)
    assert {e["worker_id"] for e in episodes} == {0, 1}
    # weights flow learner -> workers: later episodes were collected with newer versions (a
    # worker that starts late begins with the weights the other one's episodes produced)
    for worker in (0, 1):
        versions = [e["policy_version"] for e in episodes if e["worker_id"] == worker]
        assert versions == sorted(versions) and versions[-1] > versions[0], versions
    listing = boss("episodes", "ls", str(run))
    assert listing.returncode == 0 and len(listing.stdout.splitlines()) == len(episodes) + 1
    stats = boss("episodes", "stats", str(run), "--json")
    assert stats.returncode == 0, stats.stderr[-2000:]
    stats = json.loads(stats.stdout)
    assert stats["episodes"] == len(episodes) == summary["episodes"]
    assert stats["env_steps"] == sum(e["length"] for e in episodes)
    assert stats["chains_reached"] == sum(len(e["chain"]) >= 2 for e in episodes)
    assert sum(stats["skills_chosen_per_episode"].values()) == len(episodes)
    assert stats["proposals"]["calls"] >= stats["chains_reached"]  # one per chain step at least
    assert stats["summaries"]["calls"] >= stats["skills_added"]

    again = boss("bootstrap", "household", "--checkpoint", str(household_checkpoint), "--out",
                 str(run),
                 "--num-env-steps", "80", *TINY_RUN)
    assert again.returncode == 1 and "--resume" in again.stderr
    # --num-env-steps is the run's total: 160 more
    resumed = boss("bootstrap", "household", "--checkpoint", str(household_checkpoint), "--out",
                   str(run),
                   "--num-env-steps", str(summary["env_steps_in_finished_episodes"] + 160),
                   "--resume", "--learner-mode", "sync", *TINY_RUN, timeout=600)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    after = json.loads((run / "summary.json").read_text())
    assert after["episodes"] > summary["episodes"]  # counters continue from the checkpoint
    assert after["env_steps"] >= 160 and after["attempt"] == 1
    # sync: exactly --updates-per-episode updates per episode
    assert after["updates"] - summary["updates"] == 2 * (after["episodes"] - summary["episodes"])

    evaluated = boss("eval", "--checkpoint", str(run / "checkpoints" / "latest.pt"),
                     "--episodes-per-task", "1", "--json")
    assert evaluated.returncode == 0, evaluated.stderr
    assert len(json.loads(evaluated.stdout)["tasks"]) == 10


def test_bad_inputs_fail_with_one_line(boss, household_checkpoint, tmp_path):
    missing = boss("bootstrap", "household", "--checkpoint", str(tmp_path / "nope.pt"),
                   "--out", str(tmp_path / "r"))
    assert missing.returncode == 1 and "does not exist" in missing.stderr
    assert len(missing.stderr.strip().splitlines()) == 1
    bad = boss("bootstrap", "household", "--checkpoint", str(household_checkpoint), "--out",
               str(tmp_path / "r"), "--num-workers", "0")
    assert bad.returncode == 1 and "num_workers" in bad.stderr
    local = boss("bootstrap", "household", "--checkpoint", str(household_checkpoint), "--out",
                 str(tmp_path / "r"), "--transport", "local", "--ray-address", "127.0.0.1:1")
    assert local.returncode == 1 and "--transport local" in local.stderr
    assert len(local.stderr.strip().splitlines()) == 1


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stop_cluster(temp_dir: Path) -> None:
    """Kill the processes of the cluster rooted at ``temp_dir`` and their children only
    (`ray stop` would stop every Ray on the machine; the agents rename their command line)."""
    parent, matched = {}, set()
    for proc in Path("/proc").glob("[0-9]*"):
        try:
            parent[int(proc.name)] = int((proc / "stat").read_text().rsplit(")", 1)[1].split()[1])
            if str(temp_dir).encode() in (proc / "cmdline").read_bytes():
                matched.add(int(proc.name))
        except (OSError, ValueError, IndexError):
            pass
    doomed, grew = set(matched), True
    while grew:
        children = {pid for pid, ppid in parent.items() if ppid in doomed} - doomed
        doomed |= children
        grew = bool(children)
    for pid in doomed:
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass


@pytest.mark.slow  # ~1 min (a local Ray cluster)
def test_ray_job_submit_against_a_local_cluster(household_checkpoint, tmp_path):
    ray = str(VENV_BIN / "ray")
    # the job's entry point runs in the head node's environment, which must find `boss`
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    env["PATH"] = f"{VENV_BIN}{os.pathsep}{env['PATH']}"
    port, dashboard = _free_port(), _free_port()
    temp_dir = Path("/tmp") / f"ray-boss-test-{os.getpid()}"  # Ray's socket paths must be short
    started = subprocess.run(
        [ray, "start", "--head", "--port", str(port), "--node-ip-address", "127.0.0.1",
         "--num-cpus", "5", "--include-dashboard", "true", "--dashboard-host", "127.0.0.1",
         "--dashboard-port", str(dashboard), "--dashboard-agent-listen-port",
         str(_free_port()), "--temp-dir", str(temp_dir),
         "--disable-usage-stats"], env=env, capture_output=True, text=True, timeout=180)
    try:
        assert started.returncode == 0, started.stderr[-2000:]
        run = tmp_path / "job-run"
        # the entry script `ray submit` runs on the head node, for real: it adds the env and
        # --ray-address auto and joins the cluster
        command = [ray, "job", "submit", "--address", f"http://127.0.0.1:{dashboard}",
                   "--working-dir", str(ROOT), "--", "python", "deploy/submit.py",
                   "--checkpoint", str(household_checkpoint), "--out", str(run), "--num-env-steps",
                   "160", *TINY_RUN]
        for _ in range(30):  # the job agent comes up a little after the head node
            submitted = subprocess.run(command, env=env, capture_output=True, text=True,
                                       timeout=600)
            if "No available agent" not in submitted.stderr:
                break
            time.sleep(2)
        assert submitted.returncode == 0, (submitted.stdout + submitted.stderr)[-3000:]
        assert "succeeded" in submitted.stdout.lower()
        summary = json.loads((run / "summary.json").read_text())
        assert summary["episodes"] >= 2 and {e["worker_id"] for e in read_episodes(run)} == {0, 1}
        joined = json.loads((run / "config.json").read_text())
        assert joined["bootstrap"]["ray_address"] == "auto"  # added by deploy/submit.py
    finally:
        _stop_cluster(temp_dir)


def test_online_learner_ingests_versions_weights_and_resumes_the_library(
        household_checkpoint, tmp_path):
    from support import HEAT_MUG, PICK_MUG, Scripted, bootstrapper, learner_settings, run_episodes

    from boss.library import LibrarySkill, SkillLibrary
    from learner.online import OnlineLearner

    script = Scripted(PICK_MUG, {PICK_MUG: HEAT_MUG}, {(PICK_MUG, HEAT_MUG): "Heat the mug."})
    (episode,) = run_episodes(bootstrapper(script), 1)
    online = OnlineLearner(household_checkpoint, None, SkillLibrary.initial("unseen-0"),
                           learner_settings(updates_per_episode=3))
    assert online.weights_if_newer(0) is None
    stats = online.ingest(episode)
    assert stats["updates"] == 3 and stats["policy_version"] == 1
    assert stats["online_transitions"] == sum(lab.end - lab.start for lab in episode.labels)
    version, state = online.weights_if_newer(0)
    assert version == 1 and "optimizer" not in state and online.weights_if_newer(1) is None
    initial = {s.text: s.primitives[0] for s in SkillLibrary.initial("unseen-0").skills}
    # the episode's new composite came with it (a learner restarted from a checkpoint gets
    # back the skills of the episodes stored again); adding it once more changes nothing
    library = online.library_snapshot()
    assert library.texts[-1] == "Heat the mug." and library.version == 1
    added, library = online.add_skill(LibrarySkill(
        "Heat the mug.", (initial[PICK_MUG], initial[HEAT_MUG]), (PICK_MUG, HEAT_MUG)))
    assert not added and library.version == 1
    online.save(tmp_path / "ckpt.pt")
    again = OnlineLearner(household_checkpoint, None, SkillLibrary.initial("unseen-0"),
                          learner_settings(), resume_from=tmp_path / "ckpt.pt")
    resumed = again.library_snapshot()
    assert resumed.texts == library.texts and resumed.version == 1
    assert resumed.skills[-1].primitives == library.skills[-1].primitives
    assert again.trainer.policy_version == 1
    assert again.trainer.learner.step == online.trainer.learner.step



@pytest.mark.slow  # ~50 s: two runs with the real SmolLM2; one tenth of the default suite
def test_a_local_transport_run_writes_the_same_records_as_the_same_run_on_ray(
        household_dataset, tmp_path):
    """`boss bootstrap --transport local` (learner, worker and the real SmolLM2 in this
    process) and the same run on Ray store the same episodes, ledger, library and weights: one
    worker and a sync learner make the order of every call the same on both transports. From
    the shipped policy, whose first skills succeed, so the LLM proposes and names chains."""
    import torch

    from actors.launch import BootstrapRunConfig, bootstrap
    from boss.checkpoint import load_checkpoint
    from boss.config import BootstrapConfig, LLMConfig, PracticeBudget
    from boss.episode_log import read_episode
    from boss.pretrained import SHIPPED

    loop = BootstrapConfig(floorplan="unseen-0", seed=5)
    llm = LLMConfig(model="smollm2-135m", num_samples=2, max_tokens=16)
    budget = PracticeBudget(num_env_steps=120, num_workers=1, envs_per_worker=2,
                            warmup_episodes=2, learner_mode="sync")

    def run(transport):
        out = tmp_path / transport
        summary = bootstrap(BootstrapRunConfig(
            checkpoint=SHIPPED.checkpoint, dataset=household_dataset, out=out, budget=budget,
            updates_per_episode=2, frame_every=0, transport=transport), loop, llm,
            progress=False)
        episodes = []
        for meta in read_episodes(out):
            episode = read_episode(out, meta["episode_id"])
            episodes.append(({k: v for k, v in meta.items() if k not in ("file", "llm_ms")},
                             [(s["action"], s["reward"], s["language"])
                              for s in episode["steps"]]))
        state = load_checkpoint(out / "checkpoints" / "latest.pt")
        return summary, episodes, state

    threads = torch.get_num_threads()
    try:
        local, local_episodes, local_state = run("local")
    finally:
        torch.set_num_threads(threads)
    ray_summary, ray_episodes, ray_state = run("ray")
    assert local["transport"] == "local" and ray_summary["transport"] == "ray"
    assert local["updates"] > 0 and len(local_episodes) >= 3
    assert local_episodes == ray_episodes
    assert local["proposals"]["fresh_calls"] > 0  # the LLM was asked
    for key in ("episodes", "updates", "env_steps_in_finished_episodes", "library_size",
                "proposals", "first_skill"):
        assert local[key] == ray_summary[key], key
    for key in ("ledger", "library", "policy_version", "updates", "online_rows"):
        assert local_state["bootstrap"][key] == ray_state["bootstrap"][key], key
    for name, weights in local_state["learner"]["loss"].items():
        assert torch.equal(weights, ray_state["learner"]["loss"][name]), name


@pytest.mark.parametrize("cores,workers,replicas,use_llm", [(2, 2, 1, True), (2, 1, 1, True),
                                                             (16, 8, 2, True), (2, 3, 1, False),
                                                             (3, 1, 1, True)])
def test_a_local_runs_cpu_reservations_add_up_to_the_cores_with_a_thread_each(
        household_checkpoint, tmp_path, cores, workers, replicas, use_llm):
    from dataclasses import replace

    from actors.launch import BootstrapRunConfig, CpuPlan
    from boss.config import LLMConfig, NetworkConfig, PracticeBudget

    run = BootstrapRunConfig(checkpoint=household_checkpoint, out=tmp_path,
                             budget=PracticeBudget(num_workers=workers), llm_replicas=replicas)
    plan = CpuPlan.for_run(run, LLMConfig(), use_llm, local_cpus=cores)
    assert cores - 0.01 < plan.total(run, use_llm) <= cores
    actors = 1 + workers + (replicas if use_llm else 0)
    threads = plan.threads(plan.learner) + workers * plan.threads(plan.worker) + (
        replicas * plan.threads(plan.llm) if use_llm else 0)
    assert threads == max(actors, threads) and threads <= max(cores, actors)
    # a lone learner runs its update's two halves on two threads; one whose policy reads
    # the critic's trunk has no halves and keeps its reservation
    own, shared = NetworkConfig(), NetworkConfig(shared_trunk=True)
    assert CpuPlan.learner_threads(run, plan.learner, own) == max(2, plan.threads(plan.learner))
    assert CpuPlan.learner_threads(run, plan.learner, shared) == plan.threads(plan.learner)
    # on a cluster: a CPU per actor, an LLM replica one per llama.cpp thread; the ranks of a
    # group one thread each
    cluster = CpuPlan.for_run(run, LLMConfig(n_threads=3), use_llm, local_cpus=None)
    assert (cluster.learner, cluster.worker, cluster.llm) == (1.0, 1.0, 3.0)
    assert CpuPlan.learner_threads(replace(run, num_learners=2), 1.0, own) == 1


def test_weights_are_served_while_every_workers_ingests_wait_for_the_learner():
    """Each worker can have MAX_IN_FLIGHT + 1 ingests at the learner at once; when all of them
    wait (the learner lags), a weights request must still answer at once. With W + 3 shared
    threads (the old options) it queued behind them, which the scaling emulation showed as a
    learner-bound run going at 0.72 of the model's rate."""
    import ray

    from actors.launch import _init_ray
    from actors.rollout import INGEST_GROUP, MAX_IN_FLIGHT, RayLearnerClient, learner_concurrency

    class BlockingLearner:  # ingests wait, as the real one's do behind its rate limiter
        def __init__(self):
            self.gate = threading.Event()

        def ingest(self, episode) -> dict:
            self.gate.wait(60)
            return {}

        def weights_if_newer(self, version: int):
            return None

        def open(self) -> None:
            self.gate.set()

    _init_ray(None)
    try:
        num_workers = 3
        learner = ray.remote(**learner_concurrency(num_workers, "async"))(
            BlockingLearner).remote()
        clients = [RayLearnerClient(learner, ingest_group=INGEST_GROUP)
                   for _ in range(num_workers)]
        for client in clients:  # what each worker's ingests leave at the learner
            client._in_flight = [client._ingest.remote(None) for _ in range(MAX_IN_FLIGHT + 1)]
        time.sleep(1.0)  # they are all running (and waiting) now
        ray.get(learner.weights_if_newer.remote(0), timeout=5)
        ray.get(learner.open.remote(), timeout=5)
        for client in clients:
            client.drain()
    finally:
        ray.shutdown()


@pytest.mark.gpu
def test_a_cuda_learner_through_ray_trains_and_publishes(boss, household_checkpoint, tmp_path):
    """`boss bootstrap --learner-device cuda` on a local Ray: the learner actor reserves the
    GPU, updates there, and the CPU workers act with the weights it publishes."""
    run = tmp_path / "run"
    result = boss("bootstrap", "household", "--checkpoint", str(household_checkpoint), "--out",
                  str(run), "--num-env-steps", "320", "--learner-device", "cuda", *TINY_RUN,
                  timeout=600)
    assert result.returncode == 0, result.stderr[-2000:]
    summary = json.loads((run / "summary.json").read_text())
    assert summary["learner_device"] == "cuda" and summary["updates"] > 0
    versions = [e["policy_version"] for e in read_episodes(run)]
    assert max(versions) > 0  # weights made on the GPU reached the workers
