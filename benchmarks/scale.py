"""Scaling, honest on 2 cores: what was measured, what was emulated, what is a model.

* **measured**: real ``boss bootstrap`` runs (BOSS, the packaged LLM) with 1 and 2 rollout
  workers on this machine, and every actor's CPU time read from /proc while they run. The CPU
  time per unit of work is the calibration: worker ms per env step, learner ms per update, LLM
  ms per call (the replica's own answering time), LLM calls and env steps per episode, and the
  bytes of an episode and of a weight publication.
* **emulated**: a 3-node ``ray.cluster_utils.Cluster`` (head with the learner pinned to it,
  two nodes for the workers and LLM replicas) whose actors spend the calibrated costs in
  ``sleep`` (so 16 workers fit on 2 cores) but talk the way the real ones do: the real
  learner client (at most 2 episodes unacknowledged), the real sample-to-insert rate limiter,
  weights published once with ``ray.put`` and fetched by version, LLM replicas that answer one
  call at a time, round-robin. Workers 1-16 x replicas 1-4, at the calibrated learner cost and
  with a 10x faster (hypothetical) learner so the workers and the LLM become binding. A
  busy-loop variant burns the same costs as CPU time and must plateau at this machine's cores:
  proof the harness sees saturation.
* **model**: env steps/s = min(workers, LLM, learner, network) from the calibration, checked
  against every emulated point and projected for a 16-core node and a 4 x 16-core cluster.

* **learner groups** (``--num-learners N``): measured here, one update split into what N ranks
  share (losses, forward and backward) and what each does whole (optimiser step, Polyak
  update) beside the replay's sample; the shared part timed alone at B, B/2, B/4 and B/8 rows
  and fitted as a + b * rows (a rank of N pays a + b * B/N: the fixed part a does not shrink
  with N), and a gloo all-reduce of the real gradient size between
  2 and 4 processes on loopback, and real updates of 2 ranks whose gradient sums run after
  the backward (one bucket) or bucket by bucket during it (as runs do); emulated, rank 0
  spending its serial part and a + b * B/N of the shared part while N-1 peer actors on a node of
  their own spend theirs, then what the backward does not hide of the measured all-reduce
  (the overlap model, checked against the real 2-rank updates); modelled across nodes as a
  ring all-reduce over the assumed 10 Gbit/s link.

Prints one JSON object. Usage:
python benchmarks/scale.py --checkpoint CKPT [--real-env-steps 3000] [--measure-s 25]
python benchmarks/scale.py --checkpoint CKPT --calibration RUN/measured.json --learners-only
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import random
import sys
import tempfile
import threading
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from boss.scale_model import (
    NIC_BYTES_PER_S,
    Costs,
    GroupCosts,
    calibrate,
    exposed_allreduce_ms,
    model,
    node_table,
    overlap_check,
)

ROLES = {"RolloutWorker": "worker", "OnlineLearner": "learner", "LLMReplica": "llm"}


# --- measured --------------------------------------------------------------------------------

class ActorCpuSampler(threading.Thread):
    """CPU seconds (user + system) of this process's Ray actors by role, sampled from /proc:
    a process's last reading before it exits is its total."""

    def __init__(self, period_s: float = 0.5):
        super().__init__(daemon=True)
        self.period_s = period_s
        self.seconds: dict[int, tuple[str, float]] = {}
        self.series: list[tuple[float, dict[str, float]]] = []  # (unix time, by_role())
        self.stopping = threading.Event()
        self.tick = os.sysconf("SC_CLK_TCK")

    def run(self) -> None:
        while not self.stopping.is_set():
            for proc in Path("/proc").glob("[0-9]*"):
                try:
                    title = (proc / "cmdline").read_bytes().split(b"\0")[0].decode()
                    role = next((r for name, r in ROLES.items() if f"ray::{name}" in title), None)
                    if role is None:
                        continue
                    fields = (proc / "stat").read_text().rsplit(")", 1)[1].split()
                    self.seconds[int(proc.name)] = (
                        role, (int(fields[11]) + int(fields[12])) / self.tick)
                except (OSError, ValueError, IndexError):
                    pass
            self.series.append((time.time(), self.by_role()))
            self.stopping.wait(self.period_s)

    def at(self, unix_time: float) -> dict[str, float]:
        """CPU seconds by role at ``unix_time``, interpolated between samples."""
        times = [t for t, _ in self.series]
        return {role: float(np.interp(unix_time, times, [c[role] for _, c in self.series]))
                for role in ROLES.values()}

    def by_role(self) -> dict[str, float]:
        totals = {role: 0.0 for role in ROLES.values()}
        for role, seconds in self.seconds.values():
            totals[role] += seconds
        return {role: round(s, 1) for role, s in totals.items()}


def real_run(checkpoint: Path, out: Path, num_workers: int, num_env_steps: int,
             warmup_episodes: int) -> dict:
    from actors.launch import BootstrapRunConfig, bootstrap
    from boss.config import BootstrapConfig, LLMConfig, PracticeBudget
    from boss.episode_log import episode_stats

    sampler = ActorCpuSampler()
    sampler.start()
    run = BootstrapRunConfig(checkpoint=checkpoint, out=out, frame_every=0,
                             budget=PracticeBudget(num_env_steps=num_env_steps,
                                                   num_workers=num_workers,
                                                   warmup_episodes=warmup_episodes))
    try:
        summary = bootstrap(run, BootstrapConfig(floorplan="unseen-0"), LLMConfig(),
                            progress=False)
    finally:
        sampler.stopping.set()
        sampler.join()
    stats = episode_stats(out)
    return {"num_workers": num_workers, "env_steps": summary["env_steps"],
            "steady_state": steady_state(out, sampler),
            "episodes": summary["episodes"], "updates": summary["updates"],
            "seconds": summary["seconds"], "env_steps_per_s": summary["env_steps_per_s"],
            "limiter_insert_wait_s": summary["limiter_wait_s"]["insert"],
            "cpu_s_by_role": sampler.by_role(),
            "llm_calls": stats["proposals"]["fresh"] + stats["summaries"]["calls"],
            "llm_service_ms_total": stats["llm_service_ms_total"],
            "updates_per_trained_episode": summary["updates_per_trained_episode"]}


def steady_state(run_dir: Path, sampler: ActorCpuSampler) -> dict:
    """Work done and CPU seconds spent by role between the first update and the last
    progress record (the run's TensorBoard scalars carry their wall times): start-up (loading
    models, the dataset, spawning processes) and the final checkpoint are left out."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(run_dir / "tensorboard"))
    events.Reload()
    updates = events.Scalars("bootstrap/updates")
    steps = {e.step: e.value for e in events.Scalars("bootstrap/env_steps")}  # same records
    first = next(i for i, e in enumerate(updates) if e.value > 0)
    start, end = updates[first], updates[-1]
    cpu_start, cpu_end = sampler.at(start.wall_time), sampler.at(end.wall_time)
    return {"seconds": round(end.wall_time - start.wall_time, 1),
            "updates": int(end.value - start.value),
            "env_steps": int(steps[end.step] - steps[start.step]),
            "cpu_s_by_role": {r: round(cpu_end[r] - cpu_start[r], 2) for r in cpu_end}}


def payload_bytes(checkpoint: Path, run_dir: Path) -> tuple[int, int]:
    """(pickled bytes of the acting weights a worker fetches, and of an episode)."""
    from boss.episode_log import iter_logged_episodes, log_files
    from learner.checkpoint import load_learner

    learner, _ = load_learner(checkpoint)
    weights = len(pickle.dumps(learner.acting_state()))
    episodes = [len(pickle.dumps(e)) for e in iter_logged_episodes(log_files(run_dir)[0])]
    return int(weights), int(sum(episodes) / max(len(episodes), 1))


def _allreduce_rank(rank: int, world_size: int, init_method: str, floats: int, repeats: int,
                    out) -> None:
    import torch

    from learner.group import GradientGroup

    torch.set_num_threads(1)
    group = GradientGroup(rank, world_size, init_method)
    tensor = torch.ones(floats)
    times = []
    for i in range(repeats + 3):  # 3 warm-up rounds
        torch.distributed.barrier()
        start = time.perf_counter()
        group.all_reduce_sum(tensor)
        if i >= 3:
            times.append(time.perf_counter() - start)
    if rank == 0:
        out.put(1000 * float(np.median(times)))
    group.close()


def measure_allreduce(floats: int, world_sizes=(2, 4), repeats: int = 30) -> dict[int, float]:
    """Median ms of one gloo all-reduce of ``floats`` float32 between processes on loopback,
    per world size (the processes share this machine's cores: above 2 ranks here they
    contend, which makes the figure an upper bound)."""
    import torch.multiprocessing as mp

    from learner.group import free_port

    context = mp.get_context("spawn")
    result = {}
    for world_size in world_sizes:
        out = context.Queue()
        init = f"tcp://127.0.0.1:{free_port()}"
        ranks = [context.Process(target=_allreduce_rank,
                                 args=(r, world_size, init, floats, repeats, out))
                 for r in range(world_size)]
        for p in ranks:
            p.start()
        result[world_size] = round(_first_answer(out, ranks), 2)
        for p in ranks:
            p.join(timeout=60)
    return result


def _first_answer(out, processes, timeout_s: float = 600.0):
    """What rank 0 puts on ``out``; raises as soon as a rank died without answering."""
    import queue

    deadline = time.perf_counter() + timeout_s
    while time.perf_counter() < deadline:
        try:
            return out.get(timeout=1.0)
        except queue.Empty:
            dead = [p.exitcode for p in processes if p.exitcode not in (None, 0)]
            if dead:
                for p in processes:
                    p.kill()
                raise RuntimeError(f"an all-reduce rank exited with {dead[0]}") from None
    raise TimeoutError("the all-reduce ranks did not answer")


def _load_for_update(checkpoint: Path, dataset: Path | None, replay: bool = True):
    """``checkpoint``'s learner on 1 thread, and (``replay``) a replay of its offline data
    to sample batches from (which loads the sentence model)."""
    import torch

    from boss.data.dataset import SkillDataset
    from boss.models.language import LanguageEmbedder, LanguageTable, default_cache_dir
    from learner.checkpoint import load_learner
    from learner.replay import MixedReplay

    torch.set_num_threads(1)
    learner, config = load_learner(checkpoint)
    if not replay:
        return learner, None
    return learner, MixedReplay(SkillDataset.load(dataset or config.dataset.path),
                                LanguageTable(LanguageEmbedder(default_cache_dir())),
                                config.iql.batch_size, config.network.history)


def _median_ms(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1000 * float(np.median(times))


def measure_update_split(checkpoint: Path, dataset: Path | None = None, repeats: int = 20
                         ) -> dict:
    """One learner update of ``checkpoint``'s networks at its batch size on this machine,
    split into what N ranks share (losses, forward and backward on their rows; the backward
    timed apart: the window an overlapped all-reduce has) and what each does whole (the
    optimiser step and the Polyak update), beside the replay's sample; and the bytes of the
    gradients and of a batch."""
    learner, replay = _load_for_update(checkpoint, dataset)
    batch = replay.sample()
    learner.update(batch)  # warm-up; the optimiser's state exists from here

    def forward():
        learner.losses(batch)

    def gradients():
        terms = learner.losses(batch)
        learner.optimizer.zero_grad(set_to_none=True)
        sum(terms.values()).backward()

    def step():
        learner.optimizer.step()
        learner.target_updater.step()

    sample_ms, forward_ms = _median_ms(replay.sample, repeats), _median_ms(forward, repeats)
    gradients_ms, step_ms = _median_ms(gradients, repeats), _median_ms(step, repeats)
    total = sample_ms + gradients_ms + step_ms
    fixed_ms, per_row_ms, by_rows = _gradient_fit(learner, batch, repeats)
    return {"sample_ms": round(sample_ms, 2), "gradients_ms": round(gradients_ms, 2),
            "forward_ms": round(forward_ms, 2), "step_ms": round(step_ms, 2),
            "gradient_share": round(gradients_ms / total, 3),
            "gradient_fixed_share": round(min(fixed_ms / total, gradients_ms / total), 3),
            "gradient_ms_by_rows": by_rows, "gradient_fixed_ms": round(fixed_ms, 2),
            "gradient_ms_per_row": round(per_row_ms, 4),
            "backward_share": round(max(gradients_ms - forward_ms, 0.0) / total, 3),
            "gradient_bytes": 4 * learner.num_parameters(),
            "batch_bytes": len(pickle.dumps(batch))}


def _gradient_fit(learner, batch, repeats: int) -> tuple[float, float, dict[int, float]]:
    """The losses and their gradients on the first 1/N of ``batch`` for N = 1, 2, 4, 8, timed
    alone in this process, and the least-squares fit ms = a + b * rows: a rank of N does the
    gradients of B/N rows, which cost a + b * B/N, not 1/N of the whole batch's."""
    rows = [len(batch) // n for n in (1, 2, 4, 8) if len(batch) // n >= 2]
    by_rows = {}
    for n in rows:
        part = batch[:n]

        def gradients(part=part):
            terms = learner.losses(part)
            learner.optimizer.zero_grad(set_to_none=True)
            sum(terms.values()).backward()

        by_rows[n] = round(_median_ms(gradients, repeats), 2)
    xs, ys = np.array(list(by_rows)), np.array(list(by_rows.values()))
    per_row, fixed = np.polyfit(xs, ys, 1)
    return max(float(fixed), 0.0), float(per_row), by_rows


def _group_rank(rank: int, init_method: str, checkpoint: Path, dataset: Path | None,
                batches_file: str, bucket_bytes: int, out) -> None:
    """One of 2 real learner ranks: its update on its half of each batch, alone, then in a
    group whose gradient sum does not overlap the backward (one bucket), then one whose does."""
    import torch

    from learner.group import GradientGroup, shard

    learner, _ = _load_for_update(checkpoint, dataset, replay=False)  # batches come from a file
    batches = [shard(b, rank, 2) for b in torch.load(batches_file, weights_only=False)]
    group = GradientGroup(rank, 2, init_method, bucket_bytes=bucket_bytes)
    result = {"buckets_bytes": bucket_bytes}

    def run(label: str, use_group: bool) -> None:
        times = []
        for batch in batches * 2:
            torch.distributed.barrier()  # both ranks start each update together
            start = time.perf_counter()
            learner.update(batch, group if use_group else None)
            times.append(time.perf_counter() - start)
        result[label] = round(1000 * float(np.median(times[3:])), 2)

    run("alone_ms", False)
    group.bucket_bytes = 4 * learner.num_parameters()  # one bucket: summed after the backward
    run("one_bucket_ms", True)
    learner._overlap.close()
    learner._overlap, group.bucket_bytes = None, bucket_bytes
    run("overlapped_ms", True)
    result["overlapped_buckets"] = len(learner._overlap.buckets)
    if rank == 0:
        out.put(result)
    group.close()


def measure_group_overlap(checkpoint: Path, dataset: Path | None = None, updates: int = 15,
                          bucket_bytes: int = 1 << 20) -> dict:
    """Real updates of 2 learner ranks (1 thread each, on loopback): the ms per update of a
    rank alone on its half batch, in a group summing its gradients after the backward (one
    bucket), and in one summing them bucket by bucket during it (what runs use). On 2 cores
    the communication has no core of its own, so the overlap can hide less here than on a
    node with cores to spare."""
    import torch
    import torch.multiprocessing as mp

    from learner.group import free_port

    _, replay = _load_for_update(checkpoint, dataset)
    context = mp.get_context("spawn")
    with tempfile.TemporaryDirectory() as tmp:
        batches_file = str(Path(tmp) / "batches.pt")
        torch.save([replay.sample() for _ in range(updates)], batches_file)
        out = context.Queue()
        init = f"tcp://127.0.0.1:{free_port()}"
        ranks = [context.Process(target=_group_rank, args=(r, init, checkpoint, dataset,
                                                            batches_file, bucket_bytes, out))
                 for r in (0, 1)]
        for p in ranks:
            p.start()
        result = _first_answer(out, ranks)
        for p in ranks:
            p.join(timeout=60)
    result["exposed_one_bucket_ms"] = round(result["one_bucket_ms"] - result["alone_ms"], 2)
    result["exposed_overlapped_ms"] = round(result["overlapped_ms"] - result["alone_ms"], 2)
    return result


# --- emulated --------------------------------------------------------------------------------

def spend(ms: float, busy: bool) -> None:
    """Spend ``ms`` of work: asleep (an emulated dedicated core), or burning this thread's CPU
    time (so two busy actors on one core take twice as long)."""
    if not busy:
        time.sleep(ms / 1000)
        return
    until = time.thread_time() + ms / 1000
    while time.thread_time() < until:
        pass


@dataclass
class EmulatedEpisode:
    episode_id: str
    length: int
    payload: bytes


def _emulation_actors():
    import ray

    from learner.rate_limiter import SampleToInsertRatio

    class EmulatedLearner:
        """Paced like the real learner: ``updates_per_episode`` per episode's worth of rows,
        tolerance 30 updates, a new weight version every ``updates_per_episode`` updates."""

        def __init__(self, costs: Costs, busy: bool, group: GroupCosts | None = None,
                     peers: list | None = None):
            self.costs, self.busy, self.group, self.peers = costs, busy, group, peers or []
            self.rows_per_batch = 128
            self.limiter = SampleToInsertRatio(
                costs.updates_per_episode * self.rows_per_batch / costs.env_steps_per_episode,
                30 * self.rows_per_batch)
            self.env_steps = self.updates = self.version = 0
            self.published = (0, ray.put(np.zeros(costs.weights_bytes, np.uint8)))
            self.thread = threading.Thread(target=self._train, daemon=True)
            self.thread.start()

        def _update(self) -> None:
            """One update: alone, the calibrated cost; in a group of N, rank 0's serial part,
            then the gradients of its B/N rows (the fixed part whole, 1/N of the per-row part)
            while each peer spends the same for its rows, then what the backward does not
            hide of the all-reduce measured for N ranks on loopback."""
            cost = self.costs.learner_ms_per_update
            if not self.peers:
                spend(cost, self.busy)
                return
            learners = len(self.peers) + 1
            group = self.group
            rank_rows = cost * (group.gradient_fixed_share + (
                group.gradient_share - group.gradient_fixed_share) / learners)
            spend(cost * (1 - group.gradient_share), self.busy)
            pending = [peer.answer.remote(rank_rows, self.busy) for peer in self.peers]
            spend(rank_rows, self.busy)
            ray.get(pending)
            spend(exposed_allreduce_ms(self.costs, self.group, learners), self.busy)

        def _train(self) -> None:
            while self.limiter.sample(self.rows_per_batch):
                self._update()
                self.updates += 1
                if self.updates % round(self.costs.updates_per_episode) == 0:
                    self.version += 1
                    self.published = (self.version,
                                      ray.put(np.zeros(self.costs.weights_bytes, np.uint8)))

        def ingest(self, episode: EmulatedEpisode) -> dict:
            self.limiter.insert(episode.length)
            self.env_steps += episode.length
            return {}

        def weights_if_newer(self, version: int):
            return None if version >= self.published[0] else self.published

        def counters(self) -> tuple[int, int]:
            return self.env_steps, self.updates

        def stop(self) -> None:
            self.limiter.close()

    class EmulatedLLM:  # also a learner group's peer: it spends what it is asked to
        def answer(self, ms: float, busy: bool) -> None:
            spend(ms, busy)

    class EmulatedWorker:
        def __init__(self):
            import actors.rollout  # noqa: F401 (its import, torch's, is start-up work)

        def run(self, worker_id: int, learner, replicas: list, costs: Costs, busy: bool,
                duration_s: float) -> int:
            """Step for ``duration_s``. The households start as if they had been running for
            a while (each at a random point of an episode, credited in full when it ends):
            the learner's count of stored steps then measures the steady rate from the
            start, however long an episode lasts."""
            from actors.rollout import INGEST_GROUP, RayLearnerClient

            rng = random.Random(worker_id)
            client = RayLearnerClient(learner, ingest_group=INGEST_GROUP)
            payload = bytes(costs.episode_bytes)
            length = max(1, round(costs.env_steps_per_episode))
            left = [rng.randint(1, length) for _ in range(costs.envs_per_worker)]
            calls = [self._calls(rng, costs, n) for n in left]
            version, episodes, turn = 0, 0, worker_id
            deadline = time.perf_counter() + duration_s
            while time.perf_counter() < deadline:
                spend(costs.worker_ms_per_env_step * costs.envs_per_worker, busy)
                for h in range(costs.envs_per_worker):
                    left[h] -= 1
                    for _ in range(calls[h].count(left[h])):  # waits, as a worker does
                        ray.get(replicas[turn % len(replicas)].answer.remote(
                            costs.llm_ms_per_call, busy))
                        turn += 1
                    if left[h] == 0:
                        client.ingest(EmulatedEpisode(f"w{worker_id}-{episodes}", length,
                                                      payload))
                        episodes += 1
                        newer = client.weights_if_newer(version)
                        version = newer[0] if newer else version
                        left[h] = length
                        calls[h] = self._calls(rng, costs, length)
            client.drain()
            return episodes

        @staticmethod
        def _calls(rng: random.Random, costs: Costs, steps: int) -> list[int]:
            mean = costs.llm_calls_per_episode * steps / costs.env_steps_per_episode
            count = int(mean) + (rng.random() < mean - int(mean))
            return [rng.randrange(steps) for _ in range(count)]

    return EmulatedLearner, ray.remote(EmulatedLLM), ray.remote(EmulatedWorker)


class Emulation:
    """Head (1 CPU: the learner) + 2 nodes of 12 logical CPUs + a node for learner ranks 1-3;
    16 workers, 4 LLM replicas and 3 learner peers created once and reused by every
    configuration."""

    def __init__(self):
        import ray
        from ray.cluster_utils import Cluster

        # custom resources keep workers and replicas off the head and the learner on it
        self.cluster = Cluster(initialize_head=True,
                               head_node_args={"num_cpus": 1, "resources": {"learner": 1}})
        for _ in range(2):
            self.cluster.add_node(num_cpus=12, resources={"rollout": 12})
        self.cluster.add_node(num_cpus=3, resources={"learner_peer": 3})
        ray.init(address=self.cluster.address, include_dashboard=False,
                 runtime_env={"env_vars": {"PYTHONPATH": os.environ.get("PYTHONPATH", "")}})
        self.cluster.wait_for_nodes()
        self.learner_cls, llm_cls, worker_cls = _emulation_actors()
        spread = {"num_cpus": 1, "resources": {"rollout": 1}, "scheduling_strategy": "SPREAD"}
        self.workers = [worker_cls.options(**spread).remote() for _ in range(16)]
        self.replicas = [llm_cls.options(**spread).remote() for _ in range(4)]
        self.peers = [llm_cls.options(num_cpus=1, resources={"learner_peer": 1}).remote()
                      for _ in range(3)]
        ray.get([w.__ray_ready__.remote() for w in self.workers + self.replicas + self.peers])

    def point(self, costs: Costs, workers: int, replicas: int, busy: bool, warmup_s: float,
              measure_s: float, learners: int = 1, group: GroupCosts | None = None) -> dict:
        """Stored env steps/s and updates/s at the learner over ``measure_s`` after
        ``warmup_s``."""
        import ray
        from bootstrap_speed import _cpu_times  # a sibling script: benchmarks/ is on the path

        from actors.rollout import learner_concurrency

        learner = ray.remote(**learner_concurrency(workers, "async"))(self.learner_cls).options(
            num_cpus=1, resources={"learner": 1}).remote(costs, busy, group,
                                                          self.peers[:learners - 1])
        runs = [w.run.remote(i, learner, self.replicas[:replicas], costs, busy,
                             warmup_s + measure_s + 1.0)
                for i, w in enumerate(self.workers[:workers])]
        time.sleep(warmup_s)
        (steps0, updates0), busy0 = ray.get(learner.counters.remote()), _cpu_times()
        started = time.perf_counter()
        time.sleep(measure_s)
        (steps1, updates1), busy1 = ray.get(learner.counters.remote()), _cpu_times()
        seconds = time.perf_counter() - started
        ray.get(learner.stop.remote())
        ray.get(runs)
        ray.kill(learner)
        return {"workers": workers, "llm_replicas": replicas, "learners": learners,
                "env_steps_per_s": round((steps1 - steps0) / seconds, 1),
                "updates_per_s": round((updates1 - updates0) / seconds, 1),
                "machine_cpu_busy": round((busy1[0] - busy0[0]) / (busy1[1] - busy0[1]), 3)}

    def close(self) -> None:
        import ray

        ray.shutdown()
        self.cluster.shutdown()


def _beside_model(point: dict, predicted: dict) -> dict:
    """An emulated point with the model's prediction and their ratio."""
    point.update(model_env_steps_per_s=predicted["env_steps_per_s"],
                 model_binding=predicted["binding"],
                 emulated_over_model=round(point["env_steps_per_s"]
                                           / predicted["env_steps_per_s"], 2))
    return point


def sweep(emulation: Emulation, costs: Costs, workers: list[int], replicas: list[int],
          busy: bool, warmup_s: float, measure_s: float) -> list[dict]:
    points = []
    for r in replicas:
        for w in workers:
            point = emulation.point(costs, w, r, busy, warmup_s, measure_s)
            points.append(_beside_model(point, model(costs, w, r, cores=os.cpu_count()
                                                     if busy else None)))
            print(json.dumps({"busy": busy, **point}), flush=True, file=sys.stderr)
    return points


LEARNER_POINTS = [(16, 4, 1), (16, 4, 2), (16, 4, 4), (4, 1, 1), (4, 1, 4)]


def sweep_learners(emulation: Emulation, costs: Costs, group: GroupCosts, warmup_s: float,
                   measure_s: float) -> list[dict]:
    """Learner groups of 1, 2 and 4 at (workers, replicas, learners) ``LEARNER_POINTS``."""
    points = []
    for workers, replicas, learners in LEARNER_POINTS:
        point = emulation.point(costs, workers, replicas, False, warmup_s, measure_s,
                                learners, group)
        point["emulated_env_steps_per_s"] = point["env_steps_per_s"]
        points.append(_beside_model(point, model(costs, workers, replicas, learners=learners,
                                                 group=group)))
        print(json.dumps({"learner_group": True, **point}), flush=True, file=sys.stderr)
    return points


def emulate(costs: Costs, fast_learner: Costs, workers: list[int], replicas: list[int],
            warmup_s: float, measure_s: float, group: GroupCosts | None = None) -> dict:
    emulation = Emulation()
    try:
        if group is not None and workers == []:  # --learners-only
            return {"learner_group": sweep_learners(emulation, costs, group, warmup_s,
                                                    measure_s)}
        return {
            **({"learner_group": sweep_learners(emulation, costs, group, warmup_s, measure_s)}
               if group is not None else {}),
            # learner-bound at every size: the replicas change nothing, two suffice
            "calibrated": sweep(emulation, costs, workers, [min(replicas), max(replicas)],
                                False, warmup_s, measure_s),
            "learner_10x_faster": sweep(emulation, fast_learner, workers, replicas, False,
                                        warmup_s, measure_s),
            "busy_loop_learner_10x_faster": sweep(emulation, fast_learner, [1, 2, 4, 8], [1],
                                                  True, warmup_s, measure_s),
        }
    finally:
        emulation.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", type=Path, required=True)
    parser.add_argument("--real-env-steps", type=int, default=3000)
    parser.add_argument("--real-warmup-episodes", type=int, default=10,
                        help="episodes stored before training (the paper's 50 would leave "
                             "a short run few updates to calibrate on)")
    parser.add_argument("--warmup-s", type=float, default=3.0)
    parser.add_argument("--measure-s", type=float, default=25.0)
    parser.add_argument("--workers", default="1,2,4,8,16")
    parser.add_argument("--replicas", default="1,2,4")
    parser.add_argument("--calibration", type=Path, default=None,
                        help="reuse the 'measured' part of an earlier output (or the "
                             "measured.json it leaves in --out) instead of the real runs")
    parser.add_argument("--model-only", action="store_true",
                        help="with --calibration: print the calibration and the model, "
                             "no emulation")
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--dataset", type=Path, default=None,
                        help="the offline dataset of the learner group's update measurement "
                             "(default: the checkpoint's)")
    parser.add_argument("--learners-only", action="store_true",
                        help="with --calibration: emulate only the learner groups")
    args = parser.parse_args()
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    if not args.checkpoint.exists():
        parser.error(f"no checkpoint at {args.checkpoint}")
    if (args.model_only or args.learners_only) and not args.calibration:
        parser.error("--model-only and --learners-only need --calibration")
    workers = [int(w) for w in args.workers.split(",")]
    replicas = [int(r) for r in args.replicas.split(",")]
    if max(workers) > 16 or max(replicas) > 4 or min(workers + replicas) < 1:
        parser.error("--workers must be within 1-16 and --replicas within 1-4")

    if args.calibration:
        measured = json.loads(args.calibration.read_text())["measured"]
    else:
        root = Path(args.out or tempfile.mkdtemp(prefix="boss-scale-"))
        runs = [real_run(args.checkpoint, root / f"workers-{n}", n, args.real_env_steps,
                         args.real_warmup_episodes) for n in (1, 2)]
        (root / "runs.json").write_text(json.dumps(runs))  # kept whatever happens next
        weights_bytes, episode_bytes = payload_bytes(args.checkpoint, root / "workers-2")
        import ray

        if ray.is_initialized():
            ray.shutdown()
        measured = {"runs": runs, "weights_bytes": weights_bytes,
                    "episode_bytes": episode_bytes,
                    "speedup_1_to_2_workers": round(runs[1]["env_steps_per_s"]
                                                    / runs[0]["env_steps_per_s"], 2)}
        # kept before the emulation starts: --calibration reuses it
        (root / "measured.json").write_text(json.dumps({"measured": measured}))
    from boss.config import PracticeBudget

    costs = calibrate(measured["runs"][1], measured["weights_bytes"], measured["episode_bytes"],
                      PracticeBudget.envs_per_worker)
    fast_learner = replace(costs, learner_ms_per_update=costs.learner_ms_per_update / 10)
    if "overlap" not in measured.get("group", {}):  # the group's costs, measured here
        split = measure_update_split(args.checkpoint, args.dataset)
        measured["group"] = {**split, "allreduce_ms": measure_allreduce(
            split["gradient_bytes"] // 4),
            "overlap": measure_group_overlap(args.checkpoint, args.dataset)}
        if args.out:
            (Path(args.out) / "measured.json").write_text(json.dumps({"measured": measured}))
    g = measured["group"]
    group = GroupCosts.of(g)
    if args.model_only:
        emulated = None
    else:
        emulated = emulate(costs, fast_learner, [] if args.learners_only else workers,
                           replicas, args.warmup_s, args.measure_s, group)
    print(json.dumps({
        "cpus": os.cpu_count(), "measured": measured, "calibration": asdict(costs),
        "emulated": emulated,
        "model": {"this_machine_2_workers": model(costs, 2, 1, cores=os.cpu_count()),
                  "node_16_cores": node_table(costs, 16, 1),
                  "cluster_4x16_cores": node_table(costs, 16, 4),
                  "cluster_4x16_learner_10x_faster": node_table(fast_learner, 16, 4),
                  **{f"cluster_4x16_{n}_learners": node_table(costs, 16, 4, learners=n,
                                                              group=group)
                     for n in (1, 2, 4)},
                  "learner_group": asdict(group),
                  "overlap_check_2_ranks": overlap_check(g),
                  "nic_bytes_per_s_assumed": NIC_BYTES_PER_S}}))


if __name__ == "__main__":
    main()
