"""Typed configuration: one frozen dataclass per component, composed by the CLI.

Field docstrings are the command-line help. This module imports nothing heavy, so that parsing
arguments and printing ``--help`` stay fast; components import their config from here.
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal, get_args

import tyro

NEXT_SKILL_MODES = ("llm", "random", "oracle", "cic")

ImitateRows = Literal["all", "successful"]
IMITATE_ROWS: tuple[str, ...] = get_args(ImitateRows)


FIRST_SKILL_RULES = ("proportional", "softmax")
PlannerName = Literal["none", "saycan", "saycan-p", "progprompt"]
PLANNERS: tuple[str, ...] = ("none", "saycan", "saycan-p", "progprompt")


@dataclass(frozen=True)
class IQLConfig:
    """IQL hyper-parameters. Defaults are the paper's (appendix, shared hyper-parameters);
    TorchRL's own defaults differ (expectile 0.5, temperature 1, smooth-L1), so every one is
    passed explicitly. The advantage weight exp(β·A) is clipped to [0, 100] by TorchRL itself
    (the paper's "advantage clipping [0, 100]"); a test pins that behaviour."""

    expectile: float = 0.8
    """Expectile τ of the value regression."""
    beta: float = 5.0
    """Inverse temperature β of the advantage-weighted policy update."""
    gamma: float = 0.97
    """Discount factor."""
    polyak: float = 0.005
    """Target-network averaging coefficient (per update)."""
    lr: float = 1e-4
    """AdamW learning rate."""
    weight_decay: float = 0.1
    """AdamW weight decay."""
    batch_size: int = 64
    """Transitions per update (half offline, half online once online data exists)."""
    q_loss: str = "l2"
    """Regression loss of the Q heads: l2 (IQL's) or smooth_l1 (TorchRL's default)."""
    # Rows the policy loss imitates: all, or successful (rows whose label failed are left out
    # of it; the critics learn from every row). Offline rows always count as successful, so
    # only practice's rows can drop out: `boss bootstrap --imitate` sets it for a run (default:
    # the scene's), and `boss pretrain` has no such flag.
    imitate: Annotated[ImitateRows, tyro.conf.Suppress] = "all"
    # Steps of the return the actor's advantage is measured over (learner/nstep.py): 1 is
    # IQL's A = Q(s, a) - V(s); n > 1 is AWR's n-step A = sum_k<n γ^k r + γ^n V(s_t+n) - V(s),
    # which tells a 10 Hz step of a failing grasp from one of a succeeding grasp. Practice
    # sets it (`boss bootstrap --advantage-steps`, default: the scene's); the critics always
    # learn one-step TD.
    advantage_steps: Annotated[int, tyro.conf.Suppress] = 1

    def validate(self) -> None:
        if self.advantage_steps < 1:
            raise ValueError(f"advantage_steps must be at least 1, got {self.advantage_steps}")
        if self.imitate not in IMITATE_ROWS:
            raise ValueError(f"imitate must be one of {', '.join(IMITATE_ROWS)}, not "
                             f"{self.imitate!r}")
        if not 0.0 < self.expectile < 1.0:
            raise ValueError(f"expectile must be in (0, 1), got {self.expectile}")
        if not 0.0 < self.gamma <= 1.0:
            raise ValueError(f"gamma must be in (0, 1], got {self.gamma}")
        if not 0.0 < self.polyak <= 1.0:
            raise ValueError(f"polyak must be in (0, 1], got {self.polyak}")
        if self.beta < 0 or self.lr <= 0 or self.weight_decay < 0 or self.batch_size < 2:
            raise ValueError("beta, weight_decay must be >= 0, lr > 0 and batch_size >= 2")
        if self.q_loss not in ("l2", "smooth_l1"):
            raise ValueError(f"q_loss must be l2 or smooth_l1, got {self.q_loss!r}")


@dataclass(frozen=True)
class NetworkConfig:
    """Sizes of the policy and critic networks (view settings: household only)."""

    hidden: int = 256
    """Width of the MLP layers."""
    channels: int = 32
    """Feature maps of the two view convolutions."""
    language_hidden: int = 128
    """Width of the projected language embedding that drives FiLM."""
    history: int = 1
    """Observations stacked as input (1 = the current one only)."""
    dropout: float = 0.1
    """Dropout in the MLP layers (the paper's 0.1)."""
    view_size: int = 7
    """Side of the egocentric view; must match the dataset."""
    stride: int = 1
    """Stride of the second view convolution (2 shrinks the feature map of large views)."""
    shared_trunk: bool = False
    """The policy reads the critic trunk's features (detached: the actor loss still never
    trains the critic) instead of encoding the observation with an encoder of its own, so
    π, Q and V share one encoder pass (household only; an update then costs about two thirds
    as much, but trained like the shipped policy its primitives fell from 0.72 to 0.47 on
    the validation floorplans: docs/results/household-network-2)."""

    relative_positions: bool = False
    """The encoder reads where the bowl, plate, sink and rack are relative to the hand, and
    the plate, sink and rack relative to the bowl, instead of where they are on the table
    (Jaco kitchen only; the observation is the same, the encoder computes the differences):
    with four training arrangements, absolute positions let a policy tell the arrangements
    apart instead of learning to move toward a target (pretrained alike, its primitives on
    jaco-val went from 0.25 to 0.61, the plate's stayed 0: docs/results/jaco-primitives)."""

    def validate(self) -> None:
        if min(self.hidden, self.channels, self.language_hidden, self.history, self.stride) < 1:
            raise ValueError("network sizes and history must be positive")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"dropout must be in [0, 1), got {self.dropout}")


@dataclass(frozen=True)
class PretrainConfig:
    """The offline pretraining run."""

    num_updates: int = 60_000
    """Gradient updates in total (a resumed run continues up to this many)."""
    seed: int = 0
    """Seed for initialisation and sampling."""
    checkpoint_every: int = 5_000
    """Write a checkpoint every this many updates (and at the end)."""
    log_every: int = 100
    """TensorBoard scalars every this many updates."""
    num_threads: int = 2
    """Torch CPU threads."""

    def validate(self) -> None:
        if self.num_updates < 1 or self.checkpoint_every < 1 or self.log_every < 1:
            raise ValueError("num_updates, checkpoint_every and log_every must be positive")


# measured (tests/test_llm_integration.py): llama-cpp-python's server ranks nonsense above a
# sensible step, so scoring is refused over a server rather than silently wrong
SERVER_SCORES_UNTRUSTED = (
    "{what} scores continuations from echoed prompt log-probabilities, which OpenAI-compatible "
    "servers do not reliably return (llama-cpp-python's are wrong, abetlen/llama-cpp-python"
    "#1276): use a local model (no --llm.server-url) or --llm.mode sample / --planner saycan-p")


@dataclass(frozen=True)
class LLMConfig:
    """The LLM proposal service."""

    model: str = "gemma3-270m"
    """gemma3-270m (default), smollm2-135m (the weaker model) or a path to a .gguf file."""
    server_url: str | None = None
    """Use an OpenAI-compatible completions server at this URL instead of a local model."""
    mode: Literal["sample", "exact"] = "sample"
    """How propose() builds its distribution: sample (the paper's procedure) or exact."""
    num_samples: int = 10
    """Continuations sampled per proposal (the paper's N)."""
    temperature: float = 0.5
    """Sampling temperature of proposals and summary retries (the paper gives none; 0.5 put
    more mass on sensible next skills than 0.8 with Gemma 3 270M)."""
    max_tokens: int = 32
    """Longest continuation, in tokens."""
    exact_scoring: Literal["pmi", "sum", "mean"] = "pmi"
    """Exact-mode weight of a skill: pmi (log-likelihood minus its no-steps prior), sum, mean."""
    match_threshold: float = 0.0
    """Samples whose nearest library skill is less similar than this are discarded (0: every
    non-empty sample counts for its nearest skill, the paper's mapping)."""
    verb_prefix: bool = True
    """Prefix sentences with their main verb before embedding (the paper's fix)."""
    summary_retries: int = 2
    """Extra attempts when a summary fails validation, before falling back."""
    program_grammar: bool = True
    """ProgPrompt decodes under a llama.cpp grammar of the library's function calls, so every
    program is a sequence of valid calls, one per line (off: one free line, mapped to the
    nearest skills by its clauses)."""
    answer_cache: bool = True
    """Reuse answers for a repeated request (off: every proposal is a fresh draw of N
    samples, the paper's procedure, at an LLM call per proposal)."""
    proposal_pool: int = 10
    """With the cache on, a repeated proposal request draws N fresh samples and answers with
    the mean of its draws' distributions until it has this many draws, then reuses that mean:
    an estimate of the distribution the paper's procedure samples from (1: one frozen draw)."""
    parallel_samples: bool = True
    """Decode a proposal's N samples together, one llama.cpp batch per token over a shared
    prompt (the same draws as one after another, in less time); off: one after another."""
    share_prefixes: bool = True
    """With parallel samples, feed the samples that drew the same tokens so far once (they
    share the KV cells until they differ): the same draws, fewer tokens decoded."""
    sample_vocab_frequent: int = 32768
    """Sample from a copy of the local model whose output layer keeps only the tokens of the
    prompts and the environment's skill annotations, plus this many of its most frequent
    pieces (the full model's distribution conditioned on those tokens; far cheaper for
    Gemma's 262k-token vocabulary). -1: the whole vocabulary. Used where the caller names its
    skill texts (bootstrapping runs); scoring always uses the whole vocabulary."""
    n_ctx: int = 2048
    """Context window of a local model."""
    n_threads: int = 2
    """CPU threads of a local model."""
    seed: int = 0
    """Base seed of the sampler."""

    def validate(self) -> None:
        if self.mode not in ("sample", "exact"):
            raise ValueError(f"mode must be sample or exact, got {self.mode!r}")
        if self.exact_scoring not in ("pmi", "sum", "mean"):
            raise ValueError(f"exact_scoring must be pmi, sum or mean, got {self.exact_scoring!r}")
        if self.num_samples < 1 or self.max_tokens < 1 or self.summary_retries < 0:
            raise ValueError("num_samples and max_tokens must be >= 1, summary_retries >= 0")
        if self.server_url and self.mode == "exact":
            raise ValueError(SERVER_SCORES_UNTRUSTED.format(what="exact mode"))
        if self.proposal_pool < 1:
            raise ValueError(f"proposal_pool must be >= 1, got {self.proposal_pool}")
        if self.temperature < 0:
            raise ValueError(f"temperature must be >= 0, got {self.temperature}")
        if self.sample_vocab_frequent < -1:
            raise ValueError("sample_vocab_frequent must be >= 0, or -1 for the whole "
                             f"vocabulary, got {self.sample_vocab_frequent}")

RewardEmbedding = Literal["next_state", "transition"]
SKILL_DIM = 384
"""The sentence embedding's width (all-MiniLM-L6-v2; ``boss.models.language.EMBEDDING_DIM``,
which imports torch, so this module cannot read it: a test pins that the two agree)."""


@dataclass(frozen=True)
class CICConfig:
    """CIC's settings (the paper's appendix table "CIC-specific hyperparameters"; used when
    ``--next-skill cic``), with the latent skill dimension our sentence embedding's (384,
    all-MiniLM-L6-v2; the paper's 768 is all-mpnet-base-v2's: docs/departures.md)."""

    skill_dim: Annotated[int, tyro.conf.arg(name="cic-skill-dim")] = SKILL_DIM
    """Latent skill dimension: the skills are vectors in the sentence-embedding space the
    policy is conditioned on, so the embedding's."""
    hidden: Annotated[int, tyro.conf.arg(name="cic-hidden")] = 1024
    """Hidden width of the discriminator's MLPs ("CIC Hidden Dim")."""
    temperature: Annotated[float, tyro.conf.arg(name="cic-temperature")] = 0.5
    """Temperature of the contrastive loss's cosine logits ("CIC Temp")."""
    knn_k: Annotated[int, tyro.conf.arg(name="cic-knn-k")] = 12
    """Neighbours of the particle-entropy reward (the paper's "CIC K-means K": CIC has no
    k-means; it is the k of the k-nearest-neighbour estimate)."""
    knn_average: Annotated[bool, tyro.conf.arg(name="cic-knn-average")] = True
    """Reward the mean of the k nearest distances (True, "CIC K-means avg") or the k-th."""
    skill_projection: Annotated[bool, tyro.conf.arg(name="cic-skill-projection")] = True
    """Project z with an MLP before the contrastive loss ("CIC Skill Projection Layer");
    False compares the raw z with the transition embedding."""
    skill_rollout_steps: Annotated[int, tyro.conf.arg(name="cic-skill-rollout-steps")] = 200
    """Environment steps a sampled skill is followed before the environment is reset ("#
    Timesteps for each skill rollout before reset"): the length of every CIC episode."""
    learning_rate: Annotated[float, tyro.conf.arg(name="cic-learning-rate")] = 1e-4
    """Adam(W) learning rate of the discriminator: IQLConfig.lr's default, which is also the
    CIC reference's ``lr: 1e-4`` (agent/cic.yaml)."""
    weight_decay: Annotated[float, tyro.conf.arg(name="cic-weight-decay")] = 0.0
    """AdamW weight decay of the discriminator; 0 is the reference's plain Adam."""
    reward_embedding: Annotated[RewardEmbedding,
                                tyro.conf.arg(name="cic-reward-embedding")] = "next_state"
    """What the k-nearest-neighbour entropy is measured on: next_state, state_net(s') as
    CIC's reference code and the BOSS authors' CIC do, or transition, g(s, s'), the embedding
    of (s, s') the CIC paper's H(tau) is written over."""

    def validate(self) -> None:
        for name in ("skill_dim", "hidden", "knn_k", "skill_rollout_steps"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1, got {getattr(self, name)}")
        if not self.temperature > 0:
            raise ValueError(f"temperature must be > 0, got {self.temperature}")
        if not self.learning_rate > 0 or self.weight_decay < 0:
            raise ValueError(f"learning_rate must be > 0 and weight_decay >= 0, got "
                             f"{self.learning_rate} and {self.weight_decay}")
        if self.reward_embedding not in get_args(RewardEmbedding):
            raise ValueError(f"reward_embedding must be next_state or transition, not "
                             f"{self.reward_embedding!r}")


LearnerMode = Literal["async", "sync"]


@dataclass(frozen=True)
class PracticeBudget:
    """How much a bootstrapping run practises, on how many workers. Defined once; `boss
    bootstrap`, `boss report` and the main job compose it (with their own defaults)."""

    num_env_steps: int = 4000
    """Environment steps to collect in all, over all workers."""
    num_workers: int = 2
    """Rollout workers (Ray actors)."""
    envs_per_worker: int = 4
    """Environments (households, kitchens) each worker steps together, with one batched
    policy pass."""
    warmup_episodes: int = 50
    """Episodes stored before the first update (the paper's 50 initial rollouts)."""
    learner_mode: LearnerMode = "async"
    """async: the learner trains continuously, paced by a samples-per-insert rate limiter;
    sync: the updates run inside every episode's ingest and its worker waits for them."""

    def validate(self) -> None:
        if self.num_workers < 1 or self.envs_per_worker < 1 or self.num_env_steps < 1:
            raise ValueError("num_workers, envs_per_worker and num_env_steps must be positive")
        if self.warmup_episodes < 0:
            raise ValueError(f"warmup_episodes must be >= 0, got {self.warmup_episodes}")
        if self.learner_mode not in get_args(LearnerMode):
            raise ValueError(f"learner_mode must be async or sync, got {self.learner_mode!r}")


@dataclass(frozen=True)
class LearnerSettings:
    """How a bootstrapping run's learner trains, and on what: built once from the run's
    settings (``actors.launch``: the scene's defaults filled in, threads and device chosen
    for the machine) and passed whole to the learner (``learner.online.OnlineLearner``), its
    trainer and its peers. The values are checked where the user gives them
    (``BootstrapRunConfig.validate``, ``PracticeBudget.validate``)."""

    updates_per_episode: int
    """IQL updates per stored episode; a policy version is published every this many."""
    warmup_episodes: int
    """Episodes stored before the first update."""
    mode: LearnerMode
    """async: a training thread paced by the rate limiter; sync: the updates run inside every
    episode's store."""
    samples_per_insert: float | None
    """Async: online rows sampled per online row stored (None: the limiter counts episodes,
    ``updates_per_episode`` updates per episode)."""
    rate_tolerance_updates: float
    """Async: updates the learner may run ahead of or behind the ratio before sampling or
    storing waits."""
    imitate: ImitateRows
    """Online rows the policy imitates: all, or successful."""
    advantage_steps: int
    """Steps of the return the policy's advantage weight is measured over."""
    seed: int
    """Torch's generator on rank 0 (the replay's draws, dropout); rank k's is seed + k."""
    num_threads: int
    """Torch threads of each learner rank."""
    num_learners: int
    """Learner ranks sharing every update (1: one learner)."""
    device: Literal["cpu", "cuda"]
    """Where every rank updates."""
    replay_capacity_rows: int
    """Online rows the replay holds; the oldest are overwritten past it. A checkpoint's replay
    dump writes the whole capacity."""
    cic: CICConfig | None = None
    """CIC practice (``--next-skill cic``): batches of online rows only, each conditioned on
    the skill vector it was collected with, their rewards CIC's intrinsic ones, and a
    contrastive discriminator trained beside IQL; None: BOSS's learner."""

    @property
    def gpus_per_rank(self) -> int:
        """What each rank reserves on Ray."""
        return 1 if self.device == "cuda" else 0


def flat_asdict(config) -> dict:
    """``config`` as one flat dict, as the command line names its settings: the fields of a
    composed piece (a :class:`PracticeBudget`) sit beside the config's own."""
    flat = {}
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            flat.update(flat_asdict(value))
        else:
            flat[f.name] = value
    return flat


@dataclass(frozen=True)
class BootstrapConfig:
    """The BOSS loop (defaults: the paper's appendix)."""

    floorplan: str = "unseen-0"
    """Target scene; its primitive skills form the initial library."""
    next_skill: str = "llm"
    """How the next skill is chosen: llm (BOSS), random (BOSS-Rand) or oracle (each episode
    is one of the scene's evaluation tasks, its primitives in their true order, also
    labelled with the task's instruction; no LLM, no library growth: the upper bound)."""
    max_chain_skills: int = 2
    """Most library skills chained in one episode (the paper's M)."""
    next_skill_primitives_only: bool = True
    """Only primitive skills may follow the first one (the paper's appendix)."""
    max_steps_per_primitive: int = 40
    """Step budget per primitive (the paper's T)."""
    epsilon: float = 0.05
    """Probability of a uniformly random feasible action (epsilon-greedy)."""
    first_skill_rule: Literal["proportional", "softmax"] = "proportional"
    """How V(s1, z) becomes the first-skill distribution: proportional (p ~ max(V, 0)^(1/T),
    the paper's "probabilities generated from the value function" read literally) or softmax
    (p ~ exp(V / T))."""
    first_skill_temperature: float = 1.0
    """T of ``first_skill_rule``."""
    add_only_successful_chains: bool = True
    """Add a chain to the library only if all its skills succeeded (a documented deviation:
    the paper adds every attempted chain; its data is stored either way)."""
    repeat_next_skill: bool = False
    """Allow the next skill to be the one just executed (the paper does not exclude it; a
    repeated primitive, e.g. picking up the knife twice, teaches no new chain)."""
    cic: CICConfig = CICConfig()
    """CIC's settings, read only with --next-skill cic (flags --cic-skill-rollout-steps,
    --cic-knn-k, --cic-hidden, --cic-temperature, ...)."""
    seed: int = 0

    def validate(self) -> None:
        if self.next_skill not in NEXT_SKILL_MODES:
            raise ValueError(f"next_skill must be one of {', '.join(NEXT_SKILL_MODES)}, got "
                             f"{self.next_skill!r}")
        if self.first_skill_rule not in FIRST_SKILL_RULES:
            raise ValueError(f"first_skill_rule must be one of {', '.join(FIRST_SKILL_RULES)}, "
                             f"got {self.first_skill_rule!r}")
        if self.max_chain_skills < 1 or self.max_steps_per_primitive < 1:
            raise ValueError("max_chain_skills and max_steps_per_primitive must be positive")
        if not 0 <= self.epsilon <= 1 or self.first_skill_temperature <= 0:
            raise ValueError("epsilon must be in [0, 1] and first_skill_temperature > 0")
        self.cic.validate()


@dataclass(frozen=True)
class TaskEvalConfig:
    """How to evaluate zero-shot execution of a floorplan's evaluation tasks."""

    floorplan: str = "unseen-0"
    """Held-out floorplan whose 10 evaluation tasks are run (unseen-0 ... unseen-3), or jaco
    (the kitchen's 4 tasks in its held-out arrangement)."""
    episodes_per_task: int = 5
    """Episodes per task (sampled actions differ between them)."""
    seed: int = 0
    """Seed of action sampling."""
    max_steps_per_primitive: int | None = None
    """Step budget per primitive the task needs (default: the paper's 40 in the household, 100
    in the Jaco kitchen)."""
    greedy: bool = False
    """Take the most likely action instead of sampling from the policy."""
    oracle: Path | None = None
    """A `boss eval --json` report of the oracle; returns are then also reported divided by
    the oracle's return on the same task."""
    planner: PlannerName = "none"
    """none: the policy follows the instruction; saycan: the LLM scores every primitive of the
    floorplan's library, the policy executes argmax p_LLM * clamp(V, 0, 1); saycan-p: the LLM
    generates next steps (BOSS's proposal mechanism) instead of scoring them; progprompt: the
    LLM writes the task once as a program whose calls, mapped to library skills, the policy
    executes in order (a call ends when its primitive is done or after
    max_steps_per_primitive steps)."""
    saycan_score: Literal["mean", "sum"] = "mean"
    """SayCan's p_LLM: softmax of the mean token log-probability, or of the sum (the
    original SayCan)."""
    plan_log: Path | None = None
    """Append every planning decision to this JSON-lines file (planner runs only)."""
    plan_cache: Path | None = None
    """JSON-lines file of the LLM's answers, shared by evaluations (planner runs only)."""
    gif_dir: Path | None = None
    """Jaco kitchen: write each task's first episode here as an animated GIF (front and wrist
    camera, every third step)."""

    def validate(self) -> None:
        """The settings on their own; what needs the layout's scene (whether it has tasks, its
        planner) is :func:`boss.zero_shot.check_evaluation`'s."""
        if self.episodes_per_task < 1 or (self.max_steps_per_primitive or 1) < 1:
            raise ValueError("episodes_per_task and max_steps_per_primitive must be positive")
        if self.planner not in PLANNERS:
            raise ValueError(f"planner must be one of {', '.join(PLANNERS)}, got "
                             f"{self.planner!r}")
        if self.saycan_score not in ("mean", "sum"):
            raise ValueError(f"saycan_score must be mean or sum, got {self.saycan_score!r}")


@dataclass(frozen=True)
class SkillEvalConfig:
    """How to evaluate primitive-skill execution."""

    floorplans: Literal["train", "unseen", "validation"] = "train"
    """Training floorplans (random arrangements), the held-out ones (unseen: fixed
    arrangements) or the one where settings are chosen (validation: the household's val-0);
    in the Jaco kitchen the training table arrangements (jittered), the evaluation one
    (unseen) or jaco-val (validation)."""
    episodes: int = 20
    """Episodes per skill type."""
    seed: int = 0
    """Seed for floorplans, tasks, start poses, annotations and action sampling."""
    max_steps_per_skill: int | None = None
    """Steps the policy gets per primitive (default: the paper's T = 40 in the household, 100
    in the Jaco kitchen, whose expert takes 35-45 at 10 Hz)."""
    greedy: bool = False
    """Take the most likely action instead of sampling from the policy."""

    def validate(self) -> None:
        if self.episodes < 1 or (self.max_steps_per_skill or 1) < 1:
            raise ValueError("episodes and max_steps_per_skill must be positive")
        if self.floorplans not in ("train", "unseen", "validation"):
            raise ValueError(f"floorplans must be train, unseen or validation, got "
                             f"{self.floorplans!r}")


# --- what a checkpoint was trained with ------------------------------------------------------


class ConfigError(ValueError):
    """A stored configuration that does not load into this boss's dataclasses."""


@dataclass(frozen=True)
class ObservationConfig:
    """How the policy sees the world (from the dataset); actors and evaluation must match."""

    view_size: int = 7
    view_centered: bool = False
    see_through_walls: bool = False


@dataclass(frozen=True)
class DatasetRef:
    """The dataset a checkpoint was pretrained on."""

    path: str = ""
    """Where it was when the checkpoint was written ("" in a slim, shipped checkpoint)."""
    num_trajectories: int = 0
    seed: int = 0
    content_sha256: str = ""
    """Its content hash (``boss.data.dataset.content_sha256``): how a checkpoint finds its
    dataset on another machine ("" in checkpoints written before it was recorded)."""


@dataclass(frozen=True)
class TrainedConfig:
    """The configuration stored in every checkpoint."""

    network: NetworkConfig
    iql: IQLConfig
    pretrain: PretrainConfig
    dataset: DatasetRef
    observation: ObservationConfig
    scene: str = "household"
    """household or jaco: which networks the checkpoint holds."""
    gripper_weights: tuple[float, ...] = ()
    """Jaco kitchen: per-command weights of the gripper's log-likelihood (inverse frequency)."""

    @classmethod
    def from_dict(cls, data: dict, where: str = "checkpoint") -> TrainedConfig:
        """The stored dictionary as dataclasses. Settings added since it was written take
        their defaults; a setting this boss does not know (renamed, removed) is an error."""
        data = dict(data)
        if "observation" not in data:  # written before the view settings were stored
            view = data.get("network", {}).get("view_size", NetworkConfig.view_size)
            data["observation"] = {"view_size": view}
        return load_dataclass(cls, data, where)

    def to_dict(self) -> dict:
        """As stored: JSON values (tuples become lists)."""
        import json

        return json.loads(json.dumps(dataclasses.asdict(self)))


def load_dataclass(cls, data: dict, where: str, prefix: str = ""):
    """``cls(**data)``, recursively for fields that are dataclasses, with tuples restored
    from JSON lists and paths from strings; ConfigError (one line) on an unknown or missing
    setting."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: {prefix or cls.__name__} should be a table of settings")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(f"{where}: unknown setting {prefix}{unknown[0]!s} (renamed or removed "
                          "in this version of boss?)")
    hints = typing.get_type_hints(cls)
    values = {}
    for name, value in data.items():
        kind = hints.get(name)
        if dataclasses.is_dataclass(kind):
            value = load_dataclass(kind, value, where, f"{prefix}{name}.")
        elif isinstance(value, list):
            value = tuple(value)
        elif isinstance(value, str) and (kind is Path or Path in typing.get_args(kind)):
            value = Path(value)
        values[name] = value
    try:
        return cls(**values)
    except TypeError as err:
        raise ConfigError(f"{where}: {prefix or cls.__name__ + ' '}{err}") from None

