"""The throughput model of a BOSS run on a cluster: what each part of the system (rollout
workers, LLM replicas, the learner or a learner group, the head node's link, a node's cores)
could sustain alone, in env steps/s, from the costs one run on this machine measured.

``benchmarks/scale.py`` measures the costs (:func:`calibrate` turns a real run's CPU times
into :class:`Costs`; a learner group's all-reduce and gradient split into :class:`GroupCosts`)
and checks the model against emulated actors; the model itself projects to hardware we do not
have, so it lives here, importable and tested term by term (``tests/test_scale_model.py``).
"""

from __future__ import annotations

from dataclasses import dataclass

NIC_BYTES_PER_S = 1.25e9  # model assumption: a 10 Gbit/s link into the head node


@dataclass(frozen=True)
class Costs:
    """The calibration: what one unit of each actor's work costs, and how much work a step
    brings."""

    worker_ms_per_env_step: float
    learner_ms_per_update: float
    llm_ms_per_call: float
    llm_calls_per_episode: float
    env_steps_per_episode: float
    updates_per_episode: float
    envs_per_worker: int
    weights_bytes: int
    episode_bytes: int


def calibrate(run: dict, weights_bytes: int, episode_bytes: int, envs_per_worker: int) -> Costs:
    """Worker and learner costs from the steady state (CPU seconds per unit of work); the
    LLM's from its own answering times; the episode shape from the whole run."""
    steady = run["steady_state"]
    cpu = steady["cpu_s_by_role"]
    return Costs(
        worker_ms_per_env_step=round(1000 * cpu["worker"] / steady["env_steps"], 3),
        learner_ms_per_update=round(1000 * cpu["learner"] / max(steady["updates"], 1), 2),
        llm_ms_per_call=round(run["llm_service_ms_total"] / max(run["llm_calls"], 1), 1),
        llm_calls_per_episode=round(run["llm_calls"] / run["episodes"], 3),
        env_steps_per_episode=round(run["env_steps"] / run["episodes"], 2),
        updates_per_episode=run["updates_per_trained_episode"],
        envs_per_worker=envs_per_worker, weights_bytes=weights_bytes,
        episode_bytes=episode_bytes)


@dataclass(frozen=True)
class GroupCosts:
    """What a learner group (``--num-learners N``) changes, measured on this machine: the
    share of a learner's per-update CPU time that N ranks split (the forward and backward
    pass on their rows), a gloo all-reduce of the gradients between N processes on loopback
    (ms per world size), and the bytes of the gradients and of the rows sent to the peers;
    for the all-reduce that overlaps the backward pass (``learner.group``), the backward's
    share of the update and the number of gradient buckets (1: no overlap)."""

    gradient_share: float
    allreduce_ms: dict[int, float]
    gradient_bytes: int
    batch_bytes: int
    backward_share: float = 0.0
    buckets: int = 1
    # the part of gradient_share that does not shrink with a rank's rows (a in a + b * rows,
    # fitted alone); 0 in outputs measured before the fit, which split all of it by N
    gradient_fixed_share: float = 0.0

    @classmethod
    def of(cls, measured: dict) -> GroupCosts:
        """From the ``measured["group"]`` part of an output (or its measured.json)."""
        return cls(measured["gradient_share"],
                   {int(k): v for k, v in measured["allreduce_ms"].items()},
                   measured["gradient_bytes"], measured["batch_bytes"],
                   measured["backward_share"], measured["overlap"]["overlapped_buckets"],
                   measured.get("gradient_fixed_share", 0.0))


def allreduce_ms(group: GroupCosts, learners: int, nodes: int,
                 nic_bytes_per_s: float = NIC_BYTES_PER_S) -> float:
    """One update's all-reduce: measured on loopback (one node), or on ``nodes`` > 1 a ring
    all-reduce over the link, 2 (N-1)/N of the gradients each way, plus the rows rank 0 sends
    to its peers ((N-1)/N of the batch)."""
    if learners == 1:
        return 0.0
    if nodes == 1:
        if learners not in group.allreduce_ms:
            raise ValueError(f"no all-reduce measured for {learners} learners")
        return group.allreduce_ms[learners]
    ring = 2 * (learners - 1) / learners * group.gradient_bytes
    rows = (learners - 1) / learners * group.batch_bytes
    return 1000 * (ring + rows) / nic_bytes_per_s


def exposed_allreduce_ms(costs: Costs, group: GroupCosts, learners: int, nodes: int = 1,
                         nic_bytes_per_s: float = NIC_BYTES_PER_S) -> float:
    """The part of the all-reduce the backward pass does not hide. The buckets' sums run one
    after another beside the backward from the moment the first bucket is full (about
    1/buckets into it); what is left when it ends is waited for, and the last bucket, full
    only at its end, always is."""
    total = allreduce_ms(group, learners, nodes, nic_bytes_per_s)
    if learners == 1 or group.buckets <= 1:
        return total
    backward = costs.learner_ms_per_update * group.backward_share / learners
    window = backward * (1 - 1 / group.buckets)
    return max(total / group.buckets, total - window)


def learner_ms_per_update(costs: Costs, group: GroupCosts | None, learners: int,
                          nodes: int = 1, nic_bytes_per_s: float = NIC_BYTES_PER_S) -> float:
    """Rank 0's time per update: its serial part (optimiser, targets, sampling), the
    gradients of its B/N rows (a + b * B/N: the fixed part a whole, 1/N of the per-row part),
    the part of the all-reduce its backward pass does not hide."""
    if learners == 1 or group is None:
        return costs.learner_ms_per_update
    per_row = costs.learner_ms_per_update * (group.gradient_share - group.gradient_fixed_share)
    return (costs.learner_ms_per_update - per_row + per_row / learners
            + exposed_allreduce_ms(costs, group, learners, nodes, nic_bytes_per_s))


def overlap_check(measured_group: dict) -> dict:
    """The overlap model at 2 ranks against the real 2-rank updates of
    :func:`measure_group_overlap`, on the update that was timed there (1 thread)."""
    g = measured_group
    one_thread = Costs(worker_ms_per_env_step=0.0,
                       learner_ms_per_update=g["sample_ms"] + g["gradients_ms"] + g["step_ms"],
                       llm_ms_per_call=0.0, llm_calls_per_episode=0.0, env_steps_per_episode=1,
                       updates_per_episode=1, envs_per_worker=1, weights_bytes=0,
                       episode_bytes=0)
    group = GroupCosts.of(g)
    return {"model_exposed_ms": round(exposed_allreduce_ms(one_thread, group, 2), 2),
            "measured_exposed_ms": g["overlap"]["exposed_overlapped_ms"],
            "model_one_bucket_ms": group.allreduce_ms[2],
            "measured_one_bucket_ms": g["overlap"]["exposed_one_bucket_ms"]}


# --- model -----------------------------------------------------------------------------------

def model(costs: Costs, workers: int, replicas: int, llm_threads: int = 2,
          cores: float | None = None, nodes: int = 1,
          nic_bytes_per_s: float = NIC_BYTES_PER_S, learners: int = 1,
          group: GroupCosts | None = None) -> dict:
    """Env steps/s each part of the system could sustain alone, and the binding one. A worker
    steps its households together and waits for every LLM call any of them makes; the learner
    is paced at ``updates_per_episode`` updates per episode. On ``nodes`` > 1 the head's link
    carries every episode in and every weight version (one per episode's worth of updates)
    out once per other node (Ray's object store copies an object to a node once, its workers
    share that copy). ``cores`` adds the machine's CPU (the LLM using ``llm_threads``).
    ``learners`` > 1 ranks share every update (:func:`learner_ms_per_update`)."""
    per_episode = costs.env_steps_per_episode
    llm_ms_per_step = costs.llm_ms_per_call * costs.llm_calls_per_episode / per_episode
    # a call blocks the worker's households together: per env step it waits for its own calls
    worker_ms_per_step = costs.worker_ms_per_env_step + llm_ms_per_step
    terms = {
        "workers": workers * 1000 / worker_ms_per_step,
        "llm": replicas * 1000 / llm_ms_per_step if llm_ms_per_step else float("inf"),
        "learner": 1000 * per_episode / (
            learner_ms_per_update(costs, group, learners, nodes, nic_bytes_per_s)
            * costs.updates_per_episode),
    }
    if nodes > 1:
        bytes_per_step = (costs.episode_bytes + (nodes - 1) * costs.weights_bytes) / per_episode
        terms["network"] = nic_bytes_per_s / bytes_per_step
    if cores:
        cpu_ms_per_step = (costs.worker_ms_per_env_step + llm_threads * llm_ms_per_step
                           + costs.learner_ms_per_update * costs.updates_per_episode
                           / per_episode)
        terms["cores"] = cores * 1000 / cpu_ms_per_step
    binding = min(terms, key=terms.get)
    return {"env_steps_per_s": round(terms[binding], 1), "binding": binding,
            "terms": {k: round(v, 1) for k, v in terms.items()}}


def node_table(costs: Costs, cores: int, nodes: int, llm_threads: int = 2, learners: int = 1,
               group: GroupCosts | None = None) -> list[dict]:
    """Every split of ``nodes`` x ``cores`` into a core per learner rank, LLM replicas of
    ``llm_threads`` cores and rollout workers of one core."""
    rows = []
    for replicas in range(1, 5):
        workers = nodes * cores - learners - replicas * llm_threads
        if workers >= 1:
            predicted = model(costs, workers, replicas, llm_threads, nodes=nodes,
                              learners=learners, group=group)
            rows.append({"workers": workers, "llm_replicas": replicas, "learners": learners,
                         **predicted})
    return rows
