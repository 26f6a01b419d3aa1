"""``boss bootstrap``: the actor-learner system, on Ray or in one process.

Starts (or joins) a Ray cluster, then: one learner actor (IQL, replay, the skill library), an
LLM pool (``llm_service``), ``num_workers`` rollout workers. Workers stream episodes to the
learner, which trains on them and hands back newer weights; the driver
(``actors.supervisor``) watches the learner's counters, writes TensorBoard scalars, the skill
library over time and periodic checkpoints. ``--transport local`` runs the same components as
threads of this process instead (``actors.transport``).

Run directory: ``config.json``, ``checkpoints/latest.pt`` (with its replay folder beside it),
``tensorboard/``, ``library.json`` (final), ``library_history.jsonl`` (one line per observed
library version), ``episodes/worker*.mcap``, ``ray.log`` (Ray's own log lines),
``summary.json``. A resumed run adds ``config-attemptNN.json``, ``library_history-NN.jsonl``
and ``ray-NN.log``: files an earlier attempt wrote are
never changed, only the checkpoint, ``library.json`` and ``summary.json`` (the run's current
state) are replaced, atomically or at the end.

Faults: a rollout worker that dies or raises is restarted as a new incarnation (its episode ids
and log files carry it); what its logs hold that the learner lacks is stored, the episodes it
had begun are counted as lost. SIGTERM or Ctrl-C stops gracefully with a checkpoint and
``"status": "interrupted"``.
"""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Literal

from actors.supervisor import RunError, Supervisor, attempt_file, disk_full, first_line
from boss.config import (
    BootstrapConfig,
    ImitateRows,
    LearnerSettings,
    LLMConfig,
    NetworkConfig,
    PracticeBudget,
    TrainedConfig,
    load_dataclass,
)
from boss.envs.scene import scene_of
from boss.inputs import check_checkpoint_file, check_dataset_dir

__all__ = ["BootstrapRunConfig", "CpuPlan", "RunError", "bootstrap", "read_run_config",
           "with_scene_defaults"]


@dataclass(frozen=True)
class BootstrapRunConfig:
    """A bootstrapping run."""

    checkpoint: Path
    """The pretrained checkpoint (`boss pretrain`) the run starts from."""
    out: Path
    """Run directory."""
    dataset: Path | None = None
    """The offline dataset half of every batch comes from (default: the one the checkpoint
    was trained on)."""
    budget: PracticeBudget = PracticeBudget()
    """Steps, workers, warm-up and learner mode (flags --num-env-steps, --num-workers, ...)."""
    updates_per_episode: int = 15
    """IQL updates per collected episode (the paper's 15)."""
    samples_per_insert: float | None = None
    """Async: pace the learner in online rows instead, this many online rows sampled per online
    row stored (default: none; the learner counts episodes and takes exactly
    --updates-per-episode updates per episode)."""
    rate_tolerance_updates: float = 30.0
    """Async: how many updates the learner may run ahead of or behind that ratio before
    sampling or storing waits (Reverb's error_buffer, counted in updates)."""
    replay_capacity_rows: int = 200_000
    """Online rows the learner's replay holds (a ring: past it the oldest are overwritten).
    Every checkpoint's replay dump writes the whole capacity, so this also sizes a run's disk
    use; a resumed run keeps the capacity it began with."""
    imitate: ImitateRows | None = None
    """Online rows the policy imitates: all (the paper's) or successful (rows of labels that
    succeeded; the critics learn from all). Default: successful in the kitchen, all in the
    household (the scene's ``imitate``)."""
    advantage_steps: int | None = None
    """Steps of the return the policy's advantage weight is measured over (1: IQL's one-step
    Q - V; n: the n-step return minus V, learner/nstep.py; the critics learn one-step TD
    either way). Default: the scene's ``advantage_steps`` (1 in the household, 15 in the
    kitchen, chosen on jaco-val)."""
    num_learners: int = 1
    """Learner ranks (Ray actors): every IQL update is shared, each rank's gradients on
    1/N of the batch, all-reduced (learner/group.py); 1: one learner, as before."""
    learner_threads: int | None = None
    """Torch threads of each learner rank. With 2 or more on a CPU, a lone learner runs each
    update's actor and critic halves side by side, half the threads each (default: 2 for a
    lone learner, which practised faster than 1 beside 2 workers on 2 cores,
    benchmarks/practice_speed.py; ranks of a group: as many as the CPUs each reserves)."""
    learner_device: Literal["auto", "cpu", "cuda"] = "auto"
    """Where the learner ranks update: cuda (one GPU each), cpu, or auto (cuda when the Ray
    cluster, or with --transport local this machine, has a GPU per learner)."""
    llm_replicas: int = 1
    """LLM actors (one llama context each)."""
    llm_timeout_s: float = 120.0
    """A proposal or summary slower than this falls back (uniform / concatenation)."""
    llm_max_consecutive_failures: int = 10
    """After this many failed LLM calls in a row (per worker) the run stops with a checkpoint
    instead of falling back for good (which would turn BOSS into random chaining)."""
    max_llm_restarts: int = 5
    """An LLM replica whose process dies is restarted (it loads the model again) at most this
    many times; calls meanwhile go to it again once it is back."""
    no_llm: bool = False
    """Start no LLM actor: chains are named by concatenating their annotations (BOSS-Rand as
    the paper states it, single-skill practice with --max-chain-skills 1). The oracle never
    starts one."""
    frame_every: int = 4
    """Render a picture into the episode logs every this many steps (0: none)."""
    log_values: bool = True
    """Log V(s, z) of every step, for the language the policy was given (one more critic
    pass per step on the workers; `boss episodes view` plots it)."""
    episodes_per_file: int = 25
    """Episodes per MCAP file (per worker)."""
    checkpoint_every_s: float = 120.0
    """Seconds between checkpoints."""
    resume: bool = False
    """Continue the run in `out` from its checkpoint (weights, optimiser, replay, library,
    ledger, counters, RNG) up to --num-env-steps in all; episodes its logs hold that the
    checkpoint lacks are stored first."""
    resume_auto: bool = False
    """Resume if `out` holds a checkpoint, else start (for job retries: running the same
    command again after it finished changes nothing)."""
    max_learner_restarts: int = 3
    """A learner whose process dies is restarted (from the last checkpoint, replay included;
    episodes logged since are stored again from the logs) at most this many times."""
    worker_stall_timeout_s: float = 600.0
    """A rollout worker that stores no episode for this long is taken as hung, killed and
    restarted (a long LLM wait or a slow start counts against it: keep it well above those)."""
    max_worker_restarts: int = 3
    """A rollout worker that dies or raises is restarted (a new incarnation); after this many
    failures in a row without storing an episode the run stops with a checkpoint."""
    allow_unauthenticated_ray: bool = False
    """Run even though RAY_AUTH_MODE=disabled turned Ray's token authentication off."""
    ray_address: str | None = None
    """Join this Ray cluster (default: $RAY_ADDRESS, else a local Ray bound to 127.0.0.1)."""
    transport: Literal["ray", "local"] = "ray"
    """Where the learner, the workers and the LLM run: Ray actors, or threads of this one
    process (no Ray; the same components and records, for debugging and profiling; a hung
    worker stops the run instead of being killed and restarted)."""

    def validate(self) -> None:
        self.budget.validate()
        if self.updates_per_episode < 0:
            raise ValueError("updates_per_episode must be >= 0")
        if self.budget.learner_mode == "async" and self.updates_per_episode < 1:
            raise ValueError("the async learner needs updates_per_episode >= 1 (it publishes a "
                             "version every that many updates); use --learner-mode sync")
        if self.samples_per_insert is not None and not self.samples_per_insert > 0:
            raise ValueError("samples_per_insert must be positive")
        if self.replay_capacity_rows < 1:
            raise ValueError(f"replay_capacity_rows must be at least 1, got "
                             f"{self.replay_capacity_rows}")
        if self.rate_tolerance_updates < 1:  # below half a batch, neither side could ever proceed
            raise ValueError("rate_tolerance_updates must be at least 1")
        if self.advantage_steps is not None and self.advantage_steps < 1:
            raise ValueError(f"advantage_steps must be at least 1, got {self.advantage_steps}")
        check_checkpoint_file(self.checkpoint)
        if self.dataset is not None:
            check_dataset_dir(self.dataset)
        if min(self.max_worker_restarts, self.max_learner_restarts, self.max_llm_restarts) < 0:
            raise ValueError("max_worker_restarts, max_learner_restarts and max_llm_restarts "
                             "must be >= 0")
        if not self.worker_stall_timeout_s > 0:
            raise ValueError("worker_stall_timeout_s must be positive")
        if self.llm_max_consecutive_failures < 1:
            raise ValueError("llm_max_consecutive_failures must be at least 1")
        if self.num_learners < 1:
            raise ValueError(f"num_learners must be at least 1, got {self.num_learners}")
        if self.learner_threads is not None and self.learner_threads < 1:
            raise ValueError(f"learner_threads must be at least 1, got {self.learner_threads}")
        if self.transport == "local" and self.num_learners > 1:
            raise ValueError("--transport local runs one learner; --num-learners needs Ray")
        if self.transport == "local" and self.ray_address:
            raise ValueError("--transport local runs in this process; it takes no "
                             "--ray-address")
        if self.resume and self.resume_auto:
            raise ValueError("pass --resume or --resume-auto, not both")
        from boss.episode_log import log_files

        existing = Path(self.out) / "checkpoints" / "latest.pt"
        if self.resume_auto:
            return
        if existing.exists() and not self.resume:
            raise FileExistsError(f"{self.out} already holds a run; pass --resume to continue "
                                  "it or choose another --out")
        logged = bool(log_files(self.out))
        if logged and not existing.exists() and not self.resume:
            raise FileExistsError(f"{self.out} holds the episode logs of a run that wrote no "
                                  "checkpoint; pass --resume to store them and continue it, or "
                                  "choose another --out")
        if self.resume and not existing.exists() and not logged:
            raise FileNotFoundError(f"nothing to resume: {existing} does not exist")


LONE_LEARNER_THREADS = 2  # the update's two halves (see CpuPlan.learner_threads)


@dataclass(frozen=True)
class CpuPlan:
    """Ray CPU reservations per actor and the threads each one runs (torch or llama.cpp)."""

    learner: float
    worker: float
    llm: float

    @staticmethod
    def threads(cpus: float) -> int:
        return max(1, int(cpus + 1e-9))

    @staticmethod
    def learner_threads(run: BootstrapRunConfig, learner_cpus: float,
                        network: NetworkConfig) -> int:
        """Torch threads per learner rank: ``--learner-threads``; else a lone learner two at
        least (its update's actor and critic halves side by side, IQLLearner.
        run_halves_in_parallel: faster than one thread beside 2 workers on 2 cores,
        docs/results/benchmarks/practice-speed-*.json) unless its policy reads the critic's
        trunk (its update has no halves: it keeps its reservation, as intra-op threads),
        ranks of a group their reservation."""
        if run.learner_threads is not None:
            return run.learner_threads
        if run.num_learners == 1 and not network.shared_trunk:
            return max(LONE_LEARNER_THREADS, CpuPlan.threads(learner_cpus))
        return CpuPlan.threads(learner_cpus)

    @classmethod
    def for_run(cls, run: BootstrapRunConfig, llm: LLMConfig, use_llm: bool,
                local_cpus: int | None) -> CpuPlan:
        """On a local Ray (``local_cpus`` cores) the machine is shared equally between the
        learner, the workers and the LLM replicas, so the reservations add up to the cores
        (below one core each, each actor runs one thread; a lone learner runs two, see
        :meth:`learner_threads`). On a cluster every actor reserves one CPU (a lone learner
        still runs two threads: ``--learner-threads 1`` keeps it to one), an LLM replica one
        per llama.cpp thread."""
        if local_cpus is None:
            return cls(1.0, 1.0, float(llm.n_threads))
        actors = (run.num_learners + run.budget.num_workers
                  + (run.llm_replicas if use_llm else 0))
        share = int(local_cpus / actors * 10_000) / 10_000  # rounded down: they must fit
        return cls(share, share, share)

    def total(self, run: BootstrapRunConfig, use_llm: bool) -> float:
        return (self.learner * run.num_learners + self.worker * run.budget.num_workers
                + (self.llm * run.llm_replicas if use_llm else 0.0))

    def check_fits(self, run: BootstrapRunConfig, use_llm: bool) -> None:
        """Refuse a run whose actors could never all be scheduled (Ray would wait forever)."""
        import ray

        available = ray.cluster_resources().get("CPU", 0.0)
        needed = self.total(run, use_llm)
        if needed > available + 1e-6:
            raise ValueError(
                f"the run reserves {needed:g} CPUs ({run.num_learners} learners x "
                f"{self.learner:g}, "
                f"{run.budget.num_workers} workers x {self.worker:g}"
                + (f", {run.llm_replicas} LLM replicas x {self.llm:g}" if use_llm else "")
                + f") but the cluster has {available:g}; add nodes or use fewer workers")


_started_local_ray = False


def _ray_logs_to(path: Path) -> None:
    """Ray's own log lines (its ``ray`` logger: its warnings, what it says of the cluster)
    go to ``path`` in the run directory instead of the terminal, where a user sees the
    progress bar, one-line errors and the final table. Called once Ray is initialised
    (``ray.init`` resets the logger; with ``configure_logging=False`` it prints nothing)."""
    import logging

    logger = logging.getLogger("ray")
    for handler in list(logger.handlers):  # Ray's stderr handler, or an earlier run's file
        logger.removeHandler(handler)
        handler.close()
    handler = logging.FileHandler(path)
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    logger.addHandler(handler)
    logger.propagate = False
    import ray

    node = getattr(ray._private.worker, "_global_node", None)
    logger.info("this run's Ray: %s, its own logs in %s", ray.get_runtime_context().gcs_address,
                node.get_session_dir_path() if node is not None else "its session directory")


def _init_ray(address: str | None, allow_unauthenticated: bool = False) -> int | None:
    """Join ``address`` (or $RAY_ADDRESS), or start a local Ray that listens on 127.0.0.1
    only and advertises this machine's cores; returns the local Ray's CPUs (None on a
    cluster). Refuses to run with Ray's token authentication turned off unless allowed."""
    if (os.environ.get("RAY_AUTH_MODE", "").lower() == "disabled"
            and not allow_unauthenticated):
        raise ValueError("RAY_AUTH_MODE=disabled turns off Ray's token authentication, and "
                         "anyone who reaches a Ray port can run code; unset it, or pass "
                         "--allow-unauthenticated-ray")
    # every worker's result is awaited by the supervisor (restart, or stop with one line);
    # what a stopped run leaves unretrieved (a second worker that failed the same way) would
    # otherwise be printed as Ray "unhandled error" tracebacks after the one-line error
    os.environ.setdefault("RAY_IGNORE_UNHANDLED_ERRORS", "1")
    address = address or os.environ.get("RAY_ADDRESS")
    if not address:
        # Ray on Linux replaces a loopback node address by the machine's own IP (so that a
        # one-machine head can take other nodes), and then its servers bind every interface;
        # a local run keeps 127.0.0.1, so its servers bind loopback only
        os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"
    import ray
    import ray._private.ray_constants as ray_constants

    global _started_local_ray
    if ray.is_initialized():
        return int(ray.cluster_resources().get("CPU", 0)) if _started_local_ray else None
    if address:
        ray.init(address=address, log_to_driver=False, configure_logging=False)
        return None
    ray_constants.ENABLE_RAY_CLUSTER = False  # read at ray.init; the variable at import
    _write_ray_token_if_missing()
    # address="local": a fresh instance even if another Ray runs on this machine
    ray.init(address="local", num_cpus=os.cpu_count() or 2, include_dashboard=False,
             _node_ip_address="127.0.0.1", log_to_driver=False, configure_logging=False)
    _started_local_ray = True
    return int(ray.cluster_resources().get("CPU", 0))


def _write_ray_token_if_missing() -> None:
    """A local Ray with token authentication (Ray's default) makes the machine's token on its
    first run and says so on the terminal, from its C++ core ("Generated new authentication
    token and saved to ~/.ray/auth_token"), past any logging setting. Writing it first, as
    Ray would (256 random bits in an owner-only file), keeps a user's first run as quiet as
    later ones. Nothing is written when a token is given by the environment."""
    if os.environ.get("RAY_AUTH_TOKEN") or os.environ.get("RAY_AUTH_TOKEN_PATH"):
        return
    try:
        from ray._raylet import AuthenticationMode, get_authentication_mode
    except ImportError:  # a Ray without token authentication
        return
    if get_authentication_mode() != AuthenticationMode.TOKEN:
        return
    import secrets

    path = Path.home() / ".ray" / "auth_token"
    if path.exists():
        return
    path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:  # another run wrote it just now
        return
    with os.fdopen(fd, "w") as f:
        f.write(secrets.token_hex(32))


class _StopOnSignal:
    """SIGTERM or a first Ctrl-C asks the run to stop gracefully (workers finish their step
    and close their logs, the learner checkpoints); a second Ctrl-C interrupts at once."""

    def __init__(self):
        self.requested: str | None = None
        self._previous: dict = {}

    def _handle(self, signum, frame) -> None:
        if self.requested and signum == signal.SIGINT:
            raise KeyboardInterrupt
        self.requested = signal.Signals(signum).name

    def __enter__(self) -> _StopOnSignal:
        if threading.current_thread() is threading.main_thread():
            for signum in (signal.SIGTERM, signal.SIGINT):
                self._previous[signum] = signal.signal(signum, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)


def with_scene_defaults(run: BootstrapRunConfig, floorplan: str) -> BootstrapRunConfig:
    """``run`` with the practice rules it leaves to the scene (imitate, advantage_steps)
    resolved to the scene's of ``floorplan``."""
    scene = scene_of(floorplan)
    return replace(run, imitate=run.imitate or scene.imitate,
                   advantage_steps=run.advantage_steps or scene.advantage_steps)


def bootstrap(run: BootstrapRunConfig, loop: BootstrapConfig | None = None,
              llm: LLMConfig | None = None, progress: bool = True) -> dict:
    """Run BOSS (or BOSS-Rand, ``loop.next_skill="random"``; the oracle; CIC, ``"cic"``) on
    ``loop.floorplan`` to ``run.budget.num_env_steps`` steps in all (a resumed run: in all its
    attempts) and return the run's summary (``status``: complete or interrupted)."""
    loop, llm = loop or BootstrapConfig(), llm or LLMConfig()
    run = with_scene_defaults(run, loop.floorplan)  # as recorded
    dataset, pretrained = _validated(run, loop, llm)
    previous = _previous_attempt(run)
    if previous is not None:
        check_same_loop(Path(run.out), loop)
    use_llm = not run.no_llm and loop.next_skill not in ("oracle", "cic")
    out = Path(run.out)
    out.mkdir(parents=True, exist_ok=True)
    attempt = 0 if previous is None else previous.get("attempt", 0) + 1
    _write_config(out, run, loop, llm, pretrained, attempt)
    try:
        if run.transport == "local":
            return _run(run, loop, llm, dataset, pretrained.network, use_llm, previous,
                        attempt, progress, local_cpus=os.cpu_count() or 2)
        import ray.exceptions

        try:
            local_cpus = _init_ray(run.ray_address, run.allow_unauthenticated_ray)
            # after ray.init, which resets Ray's logger
            _ray_logs_to(out / attempt_file("ray.log", attempt))
            return _run(run, loop, llm, dataset, pretrained.network, use_llm, previous,
                        attempt, progress, local_cpus)
        except ray.exceptions.RayError as err:
            raise disk_full(err, out) or RunError(f"the run failed: {first_line(err)}"
                                                  ) from None
    except OSError as err:  # the learner's checkpoint, the summary, a log of this process
        full = disk_full(err, out)
        if full is None:
            raise
        raise full from None


def _run(run: BootstrapRunConfig, loop: BootstrapConfig, llm: LLMConfig, dataset: Path,
         network: NetworkConfig, use_llm: bool, previous: dict | None, attempt: int,
         progress: bool, local_cpus: int | None) -> dict:
    """Start the learner, the LLM and the workers on the run's transport, supervise them to
    the budget, and write the summary."""
    from actors.transport import LearnerArgs, LLMArgs, LocalTransport, RayTransport

    out = Path(run.out)
    cpus = CpuPlan.for_run(run, llm, use_llm, local_cpus)
    checkpoint = out / "checkpoints" / "latest.pt"
    settings = LearnerSettings(
        updates_per_episode=run.updates_per_episode,
        warmup_episodes=run.budget.warmup_episodes, mode=run.budget.learner_mode,
        samples_per_insert=run.samples_per_insert,
        rate_tolerance_updates=run.rate_tolerance_updates, imitate=run.imitate,
        advantage_steps=run.advantage_steps, seed=loop.seed,
        num_threads=CpuPlan.learner_threads(run, cpus.learner, network),
        num_learners=run.num_learners, replay_capacity_rows=run.replay_capacity_rows,
        device=learner_device(run), cic=loop.cic if loop.next_skill == "cic" else None)
    learner = LearnerArgs(
        settings, run.checkpoint, dataset, loop.floorplan, restart_from=checkpoint,
        resume_from=(checkpoint if previous is not None and not previous.get("from_logs_only")
                     else None))
    llm_args = None
    if use_llm:
        texts = LLMArgs.texts_of(loop.floorplan, dataset)
        texts_file = out / "llm_skill_texts.json"
        texts_file.write_text(json.dumps(texts))
        llm_args = LLMArgs(replace(llm, n_threads=cpus.threads(cpus.llm)),
                           scene_of(loop.floorplan).prompt_context(), run.llm_replicas,
                           run.llm_timeout_s, run.llm_max_consecutive_failures, cpus.llm,
                           texts, texts_file, run.max_llm_restarts)
    transport = None
    try:
        if run.transport == "local":
            transport = LocalTransport(learner, llm_args, run.budget.num_workers)
        else:
            cpus.check_fits(run, use_llm)
            if local_cpus is None:
                check_shared_storage(out)
            transport = RayTransport(learner, llm_args, cpus.learner, run.budget.num_workers,
                                     run.max_learner_restarts)
        with _StopOnSignal() as stop:  # after ray.init, which installs handlers of its own
            started, started_at = time.perf_counter(), time.time()
            supervisor = Supervisor(transport, run, loop, cpus.worker,
                                    cpus.threads(cpus.worker), out, progress, stop, attempt)
            supervisor.run(previous)
            summary = _summarise(transport, run, loop, llm if use_llm else None, supervisor,
                                 time.perf_counter() - started, started_at)
    finally:
        if transport is not None:
            transport.shutdown()
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


def learner_device(run: BootstrapRunConfig) -> Literal["cpu", "cuda"]:
    """The device the run's learner ranks update on (``--learner-device``, auto resolved).
    On Ray the first rank is pinned to the driver's node (its replay lives in that node's
    memory, its checkpoint on that disk; ``actors.transport``), so cuda needs a GPU there and
    one per further rank anywhere in the cluster; a run that could not be placed is refused
    (Ray would wait for it forever), and auto then means cpu."""
    if run.transport == "local":
        import torch

        here = cluster = torch.cuda.device_count()
    else:
        here, cluster = _ray_gpus()
    fits = here >= 1 and cluster >= run.num_learners
    if run.learner_device == "auto":
        return "cuda" if fits else "cpu"
    if run.learner_device == "cuda" and not fits:
        where = "this machine" if run.transport == "local" else "the cluster"
        if cluster < run.num_learners:
            raise ValueError(f"--learner-device cuda needs a GPU per learner "
                             f"({run.num_learners}); {where} has {cluster}")
        raise ValueError("--learner-device cuda: the first learner runs on the driver's node, "
                         "which has no GPU (the cluster's are on other nodes); start the run "
                         "on a GPU node or use --learner-device cpu")
    return run.learner_device


def _ray_gpus() -> tuple[int, int]:
    """(GPUs of the node this driver runs on, GPUs of the whole Ray cluster)."""
    import ray

    node_id = ray.get_runtime_context().get_node_id()
    node = next((n for n in ray.nodes() if n["NodeID"] == node_id and n["Alive"]), None)
    here = int(node["Resources"].get("GPU", 0)) if node else 0
    return here, int(ray.cluster_resources().get("GPU", 0))


def check_shared_storage(out: Path, timeout_s: float = 60.0) -> None:
    """Refuse a run directory that some node of the cluster cannot read: workers there would
    write their episode logs where the driver, the learner and ``--resume`` never look."""
    import ray
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    nodes = [n["NodeID"] for n in ray.nodes() if n["Alive"] and n["Resources"].get("CPU")]
    if len(nodes) < 2:
        return
    token = os.urandom(8).hex()
    marker = Path(out).resolve() / f".shared-storage-check-{token}"
    marker.write_text(token)
    try:
        reader = ray.remote(num_cpus=0)(_reads_token)
        reads = {node: reader.options(scheduling_strategy=NodeAffinitySchedulingStrategy(
            node, soft=False)).remote(str(marker), token) for node in nodes}
        blind = [node[:12] for node, ref in reads.items() if not ray.get(ref, timeout=timeout_s)]
    finally:
        marker.unlink(missing_ok=True)
    if blind:
        raise ValueError(f"--out {out} is not on storage every node sees (nodes "
                         f"{', '.join(blind)} cannot read it); use a shared mount such as NFS")


def _reads_token(path: str, token: str) -> bool:
    try:
        return Path(path).read_text() == token
    except OSError:
        return False


def _previous_attempt(run: BootstrapRunConfig) -> dict | None:
    """The checkpoint's bootstrapping state when this invocation resumes a run, else None."""
    from boss.checkpoint import load_checkpoint
    from boss.episode_log import log_files

    path = Path(run.out) / "checkpoints" / "latest.pt"
    if not path.exists() and log_files(run.out) and (run.resume or run.resume_auto):
        # killed before its first checkpoint: it starts again from the pretrained policy and
        # stores what its logs hold first (left alone, those episodes would be lost)
        attempts = len(list(Path(run.out).glob("config*.json")))
        return {"attempt": max(attempts - 1, 0), "budget_done": 0, "from_logs_only": True}
    if not (run.resume or (run.resume_auto and path.exists())):
        return None
    state = load_checkpoint(path).get("bootstrap")
    if state is None:
        raise ValueError(f"{path} is not a bootstrapping checkpoint")
    return state


def _validated(run: BootstrapRunConfig, loop: BootstrapConfig,
               llm: LLMConfig) -> tuple[Path, TrainedConfig]:
    """Check the configs; returns the dataset the offline half of the batches comes from and
    the pretrained checkpoint's configuration."""
    run.validate()
    loop.validate()
    llm.validate()
    if run.no_llm and loop.next_skill == "llm":
        raise ValueError("--no-llm needs --next-skill random or oracle (or cic; BOSS "
                         "proposes next skills with the LLM)")
    from boss.checkpoint import load_checkpoint, trained_config
    from boss.pretrained import dataset_for

    # fails early, with one line, if unusable
    pretrained = trained_config(load_checkpoint(run.checkpoint), run.checkpoint)
    scene = scene_of(loop.floorplan).name
    if pretrained.scene != scene:
        raise ValueError(f"checkpoint {run.checkpoint} holds a {pretrained.scene} policy; "
                         f"{loop.floorplan} needs a {scene} one")
    if loop.next_skill == "cic":
        check_cic_run(run, loop, pretrained)
    dataset = dataset_for(pretrained.dataset, run.dataset)
    if not (dataset / "manifest.json").is_file():
        raise FileNotFoundError(f"{dataset} holds no dataset (no manifest.json)")
    return dataset, pretrained


def check_cic_run(run: BootstrapRunConfig, loop: BootstrapConfig,
                  pretrained: TrainedConfig) -> None:
    """Refuse the settings a CIC run (``--next-skill cic``) cannot honour, with one line each:
    every row of a CIC episode belongs to a non-terminal label whose reward the learner
    computes, so the rules that read labels' success or stored returns would silently change
    what CIC trains on."""
    from boss.models.language import EMBEDDING_DIM

    scene = scene_of(loop.floorplan)
    scene.state_feature_dim(pretrained.observation)  # a scene without state features: refused
    if loop.cic.skill_dim != EMBEDDING_DIM:
        raise ValueError(f"--cic-skill-dim must be the policy's language width "
                         f"{EMBEDDING_DIM} (the skills condition it), got {loop.cic.skill_dim}")
    if run.num_learners > 1:
        raise ValueError("--next-skill cic trains its discriminator on one learner; "
                         "--num-learners must be 1")
    if run.imitate == "successful":
        raise ValueError("--next-skill cic labels no row successful (its episodes end when "
                         "their time is up); use --imitate all")
    if run.advantage_steps > 1:
        raise ValueError("--next-skill cic rewards each row when it is trained on, so the "
                         "n-step returns stored with the rows would miss the intrinsic reward; "
                         "use --advantage-steps 1")
    if pretrained.iql.batch_size < loop.cic.knn_k:
        raise ValueError(f"CIC's reward with --cic-knn-k {loop.cic.knn_k} needs batches of "
                         f"at least that many rows; the checkpoint's batch_size is "
                         f"{pretrained.iql.batch_size}")


def read_run_config(out: Path) -> tuple[BootstrapRunConfig, BootstrapConfig, LLMConfig]:
    """The run, loop and LLM settings a run's ``config.json`` records, loaded back into their
    dataclasses (settings added since take their defaults; one this version does not know
    fails with one line naming it)."""
    path = out / "config.json"
    data = json.loads(path.read_text())
    run = dict(data["bootstrap"])
    budget = {f.name for f in fields(PracticeBudget)}
    if budget & run.keys():  # written before the budget was its own piece
        run["budget"] = {k: run.pop(k) for k in list(run) if k in budget}
    return (load_dataclass(BootstrapRunConfig, run, str(path)),
            load_dataclass(BootstrapConfig, data["loop"], str(path)),
            load_dataclass(LLMConfig, data["llm"], str(path)))


def check_same_loop(out: Path, loop: BootstrapConfig) -> None:
    """A resumed run must practise as it began: its loop settings (config.json's, loaded back
    into :class:`BootstrapConfig`; settings added since take their defaults) must equal this
    invocation's, else one line names each that changed."""
    if not (out / "config.json").is_file():  # a run from before config.json: nothing to check
        return
    saved = asdict(read_run_config(out)[1])
    changed = [f"--{name.replace('_', '-')} {value!r} (the run began with {saved[name]!r})"
               for name, value in asdict(loop).items() if saved[name] != value]
    if changed:
        raise ValueError(f"a resumed run keeps its loop settings; changed: {'; '.join(changed)}")


def _write_config(out: Path, run: BootstrapRunConfig, loop: BootstrapConfig, llm: LLMConfig,
                  pretrained: TrainedConfig, attempt: int) -> None:
    """``config.json`` for the first attempt, ``config-attempt01.json`` ... for resumes: a file
    written by an earlier attempt is never changed."""
    name = "config.json" if attempt == 0 else f"config-attempt{attempt:02d}.json"
    (out / name).write_text(json.dumps(
        {"bootstrap": json.loads(json.dumps(asdict(run), default=str)), "loop": asdict(loop),
         "llm": asdict(llm), "pretrained": pretrained.to_dict(), "attempt": attempt}, indent=2))


def seconds_by_phase(stored_at: dict[str, float], started_at: float,
                     seconds: float) -> dict[str, float | None]:
    """Where this invocation's ``seconds`` went, from the learner's wall-clock times of the
    first, the latest warm-up and the latest episode it stored (``stored_at``): ``start``
    until the first episode was stored (Ray's actors, their imports and models, the first
    episodes' steps), ``warmup`` from there to the warm-up's last episode (no updates yet),
    ``practice`` from there to the last stored episode, ``finish`` after it (the updates the
    ratio still owed, the last checkpoint). A phase this invocation did not see is None: the
    warm-up of a run resumed after it, everything of a run that stored nothing. A learner that
    Ray restarted during the run keeps the times of its new process only, so its ``start``
    then reaches to its first episode after the restart."""
    first, warm, last = (stored_at.get(k) for k in ("first", "warmup_last", "last"))
    if first is None:
        return {"start": None, "warmup": None, "practice": None, "finish": None}

    def span(a: float, b: float) -> float:
        return round(max(b - a, 0.0), 1)

    return {"start": span(started_at, first),
            "warmup": None if warm is None else span(first, warm),
            "practice": span(first if warm is None else warm, last),
            "finish": span(last, started_at + seconds)}


def _summarise(transport, run: BootstrapRunConfig, loop: BootstrapConfig,
               llm: LLMConfig | None, watch: Supervisor, seconds: float,
               started_at: float) -> dict:
    out = Path(run.out)
    results = watch.results
    library = transport.call("library_snapshot")
    stats = transport.call("stats")
    (out / "library.json").write_text(json.dumps(library.to_json(), indent=2))
    env_steps = sum(r["env_steps"] for r in results)
    worker_episodes = sum(r["episodes"] for r in results)
    return {
        "status": watch.status, "attempt": watch.attempt, "transport": run.transport,
        "run_dir": str(out), "checkpoint": str(out / "checkpoints" / "latest.pt"),
        "seconds": round(seconds, 1), "floorplan": loop.floorplan,
        "next_skill": loop.next_skill, "llm": llm.model if llm else None,
        "max_chain_skills": loop.max_chain_skills, "num_workers": run.budget.num_workers,
        # steps the workers of this invocation took (with unfinished episodes), and the steps
        # of the episodes stored in all (every attempt) and before this invocation
        "env_steps": env_steps, "env_steps_in_finished_episodes": stats["env_steps"],
        "env_steps_stored_before": watch.stored_before, "num_env_steps": run.budget.num_env_steps,
        "episodes": stats["episodes"], "updates": stats["updates"],
        "worker_restarts": watch.worker_restarts, "workers_hung": watch.workers_hung,
        "suspended_s": round(watch.suspended_s, 1),
        "learner_restarts": watch.learner_restarts,
        "updates_lost_in_learner_restarts": watch.updates_lost,
        "episodes_recovered_from_logs": watch.episodes_recovered,
        "episodes_lost_in_progress": watch.episodes_lost_in_progress,
        "episodes_unfinished_at_end": sum(r["unfinished_episodes"] for r in results),
        "episodes_sent_twice": stats["duplicates_skipped"],
        "warmup_episodes": run.budget.warmup_episodes,
        "env_steps_per_s": round(env_steps / seconds, 1),
        "seconds_by_phase": seconds_by_phase(stats.get("stored_at", {}), started_at, seconds),
        "updates_per_s_learner": stats["updates_per_s"],
        "learner_mode": run.budget.learner_mode, "num_learners": stats["num_learners"],
        "learner_device": stats["learner_device"],
        "updates_per_trained_episode": stats["updates_per_trained_episode"],
        "samples_per_insert": stats["samples_per_insert"],
        "samples_per_insert_achieved": stats["samples_per_insert_achieved"],
        "learner_threads": stats.get("learner_threads"),
        "learner_parallel_halves": stats.get("learner_parallel_halves"),
        "learner_seconds": stats.get("learner_seconds"),
        "limiter_wait_s": {"insert": stats["limiter_insert_wait_s"],
                           "sample": stats["limiter_sample_wait_s"]},
        "policy_lag_mean": stats["policy_lag_mean"],
        "policy_lag_updates_mean": stats["policy_lag_updates_mean"],
        "llm_ms_per_episode": round(sum(r["llm_ms_per_episode"] * r["episodes"]
                                        for r in results) / max(worker_episodes, 1), 1),
        "llm_failures": sum(r["llm_failures"] for r in results),
        "first_skill": {"rule": loop.first_skill_rule,
                        "temperature": loop.first_skill_temperature,
                        **{k.split("/", 1)[1]: v for k, v in stats.items()
                           if k.startswith("first_skill/")}},
        "proposals": {k.split("/", 1)[1]: v for k, v in stats.items()
                      if k.startswith("proposals/")},
        "library_size": len(library.skills), "library_version": library.version,
        "episode_logs": str(out / "episodes"), "workers": results}
