"""Implicit Q-Learning on TorchRL's losses, language-conditioned (the paper's §3.1).

The learner holds π(a|s,z), two Q heads and a V head on one shared critic trunk. The scene
builds the policy network and the trunk (``Scene.policy_network``, ``Scene.critic_trunk``);
the learner adds the heads and loss of the scene's action space and knows no simulator:
:class:`torchrl.objectives.DiscreteIQLLoss` for masked discrete actions (the household),
:class:`torchrl.objectives.IQLLoss` for a displacement and a gripper command (the Jaco kitchen:
a Gaussian over the end-effector displacement and a categorical command,
:class:`HybridAction`). One update:

1. critic trunk features for s (with gradient) and s' (without);
2. the three TorchRL loss terms: Q regression to r + γ·V_target(s'), expectile regression of V
   towards min(Q_target), and advantage-weighted log-likelihood of the data action (the policy
   sees the critic features detached, so the actor loss never trains the critic; with
   ``imitate = "successful"`` only rows of labels that succeeded count in it; with
   ``advantage_steps = n > 1`` the advantage is the n-step one of :mod:`learner.nstep`);
3. one AdamW step over all parameters, then Polyak averaging of the target heads.

The interface is Acme-like: ``update(batch) -> metrics``, ``state_dict()``,
``load_state_dict()``, plus ``values(batch)`` for V(s, z) queries.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import torch
import torch.distributions as D
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.modules import MaskedCategorical, ProbabilisticActor
from torchrl.objectives import DiscreteIQLLoss, IQLLoss, SoftUpdate
from torchrl.objectives.utils import distance_loss

from boss.config import IQLConfig, NetworkConfig
from boss.envs.actions import DeltaGripper, MaskedDiscrete
from boss.envs.scene import Scene, get_scene
from boss.models import networks
from boss.models.networks import critic_head
from learner.acting import acting_state_of
from learner.group import OverlappedGradientSum


class NonFiniteLossError(FloatingPointError):
    """A loss became NaN or infinite; the update was not applied."""


@dataclass
class _Parts:
    policy: nn.Module
    critic_trunk: nn.Module
    loss: IQLLoss
    critic_in_keys: tuple[str, ...]
    gripper_weights: torch.Tensor | None = None  # HybridAction's, for a DeltaGripper space
    shared_trunk: bool = False  # the policy reads the critic trunk's features


def _discrete_parts(scene: Scene, network: NetworkConfig, iql: IQLConfig) -> _Parts:
    """Masked categorical actions: the policy's logits, one Q value per action."""
    in_keys = (*scene.obs_keys, "language")
    num_actions = scene.actions.num_actions
    policy = scene.policy_network(network)
    trunk = scene.critic_trunk(network)
    # a shared trunk: the actor reads the features TorchRL's actor loss gets detached
    actor_in_keys = ["critic_features"] if network.shared_trunk else list(in_keys)
    actor = ProbabilisticActor(
        TensorDictModule(policy, in_keys=actor_in_keys, out_keys=["logits"]),
        in_keys={"logits": "logits", "mask": "action_mask"}, out_keys=["action"],
        distribution_class=MaskedCategorical)
    h = trunk.output_dim
    qvalue = TensorDictModule(critic_head(h, num_actions, network.hidden, network.dropout),
                              in_keys=["critic_features"], out_keys=["state_action_value"])
    value = TensorDictModule(critic_head(h, 1, network.hidden, network.dropout),
                             in_keys=["critic_features"], out_keys=["state_value"])
    loss = DiscreteIQLLoss(actor, qvalue, value, action_space="categorical", num_qvalue_nets=2,
                           loss_function=iql.q_loss, temperature=iql.beta,
                           expectile=iql.expectile)
    return _Parts(policy, trunk, loss, in_keys, shared_trunk=network.shared_trunk)


class HybridAction(D.Distribution):
    """π(a|s,z) of a :class:`~boss.envs.actions.DeltaGripper` space: a diagonal Gaussian over
    the displacement and an independent categorical over the gripper command. Action rows are
    ``[dx, dy, dz, gripper]`` (the dataset's ACTION_LAYOUT). The gripper's log-likelihood is
    scaled per class by ``gripper_weights``: the commands are imbalanced (close is rare), and
    the paper weights the gripper loss inversely to each class's frequency."""

    arg_constraints: dict = {}

    def __init__(self, loc, scale, gripper_logits, gripper_weights=None):
        self.displacement = D.Independent(D.Normal(loc, scale), 1)
        self.gripper = D.Categorical(logits=gripper_logits)
        self.gripper_weights = gripper_weights
        super().__init__(batch_shape=loc.shape[:-1], validate_args=False)

    def log_prob(self, action: torch.Tensor) -> torch.Tensor:
        command = action[..., 3].long()
        gripper = self.gripper.log_prob(command)
        if self.gripper_weights is not None:
            gripper = gripper * self.gripper_weights.to(gripper.device, gripper.dtype)[command]
        return self.displacement.log_prob(action[..., :3]) + gripper

    def sample(self, sample_shape=()) -> torch.Tensor:
        return torch.cat([self.displacement.sample(sample_shape),
                          self.gripper.sample(sample_shape).unsqueeze(-1).float()], dim=-1)

    @property
    def mode(self) -> torch.Tensor:
        return torch.cat([self.displacement.mean,
                          self.gripper.logits.argmax(-1, keepdim=True).float()], dim=-1)

    @property
    def deterministic_sample(self) -> torch.Tensor:
        return self.mode


class _HybridQ(nn.Module):
    """Q(s, a): the trunk's features with the displacement and the gripper command one-hot,
    through a LayerNorm head."""

    def __init__(self, feature_dim: int, network: NetworkConfig, num_commands: int):
        super().__init__()
        self.num_commands = num_commands
        self.head = critic_head(feature_dim + 3 + num_commands, 1, network.hidden,
                                network.dropout)

    def forward(self, features, action):
        command = nn.functional.one_hot(action[..., 3].long(), self.num_commands)
        return self.head(torch.cat([features, action[..., :3], command.to(features.dtype)], -1))


def _delta_gripper_parts(scene: Scene, network: NetworkConfig, iql: IQLConfig,
                         gripper_weights: tuple[float, ...]) -> _Parts:
    """A displacement and a gripper command: Gaussian and categorical, Q(s, a) on both."""
    in_keys = (*scene.obs_keys, "language")
    num_commands = len(scene.actions.commands)
    policy = scene.policy_network(network)
    trunk = scene.critic_trunk(network)
    weights = torch.tensor(gripper_weights, dtype=torch.float32) if gripper_weights else None
    actor = ProbabilisticActor(
        TensorDictModule(policy, in_keys=[*in_keys, "critic_features"],
                         out_keys=["loc", "scale", "gripper_logits"]),
        in_keys=["loc", "scale", "gripper_logits"], out_keys=["action"],
        distribution_class=HybridAction, distribution_kwargs={"gripper_weights": weights})
    qvalue = TensorDictModule(_HybridQ(trunk.output_dim, network, num_commands),
                              in_keys=["critic_features", "action"],
                              out_keys=["state_action_value"])
    value = TensorDictModule(critic_head(trunk.output_dim, 1, network.hidden, network.dropout),
                             in_keys=["critic_features"], out_keys=["state_value"])
    loss = IQLLoss(actor, qvalue, value, num_qvalue_nets=2, loss_function=iql.q_loss,
                   temperature=iql.beta, expectile=iql.expectile)
    return _Parts(policy, trunk, loss, in_keys, weights)


def _on_cpu(state):
    """``state`` (nested dicts and lists of tensors) with its tensors on the CPU."""
    if torch.is_tensor(state):
        return state.cpu()
    if isinstance(state, dict):
        return type(state)((k, _on_cpu(v)) for k, v in state.items())
    if isinstance(state, list | tuple):
        return type(state)(_on_cpu(v) for v in state)
    return state


def inverse_frequency_weights(counts: list[int]) -> tuple[float, ...]:
    """Per-class weights ∝ 1 / count, scaled so that their mean over the data is 1."""
    present = sum(int(c) > 0 for c in counts)
    total = sum(int(c) for c in counts)
    return tuple(round(total / (present * max(int(c), 1)), 6) for c in counts)


# --- the critic heads as plain tensor functions ------------------------------------------------
# TorchRL keeps the heads' parameters in TensorDictParams ([K, ...] for the K Q heads) and calls
# the heads by swapping them into a module under vmap; the update reads the same parameters and
# runs the heads as a few tensor ops instead (one matmul for the first layer of all K heads, the
# output row of the data action only), which is the same function with a fraction of the calls.


def _head_tensors(params, prefix: tuple[str, ...]) -> tuple[torch.Tensor, ...]:
    """(w1, b1, norm weight, norm bias, w2, b2) of a :func:`critic_head` (Linear, LayerNorm,
    ReLU, Dropout, Linear) in ``params`` under ``prefix``, stacked [K, ...] for K heads."""
    def get(index: str, name: str) -> torch.Tensor:
        return params.get((*prefix, index, name))

    return (get("0", "weight"), get("0", "bias"), get("1", "weight"), get("1", "bias"),
            get("4", "weight"), get("4", "bias"))


def _hidden(x: torch.Tensor, w1, b1, norm_w, norm_b, dropout: float, training: bool
            ) -> torch.Tensor:
    """The first layer, LayerNorm, ReLU and dropout of K stacked heads on one input:
    x [B, D], w1 [K, H, D] -> [B, K, H]."""
    k, h, d = w1.shape
    hidden = nn.functional.linear(x, w1.reshape(k * h, d), b1.reshape(k * h)).view(-1, k, h)
    hidden = nn.functional.layer_norm(hidden, (h,)) * norm_w + norm_b
    return networks.dropout(torch.relu(hidden), dropout, training)


def _chosen_output(hidden: torch.Tensor, w2: torch.Tensor, b2: torch.Tensor,
                   index: torch.Tensor | None) -> torch.Tensor:
    """The heads' output unit ``index`` [B] of each row (all K heads), or their only unit:
    hidden [B, K, H], w2 [K, O, H] -> [K, B]."""
    if index is None:  # one output unit (V, or Q(s, a) of a continuous action)
        return torch.einsum("bkh,kh->kb", hidden, w2[:, 0]) + b2[:, :1]
    rows = w2[:, index]  # [K, B, H]: only the data action's row of each head
    return torch.einsum("bkh,kbh->kb", hidden, rows) + b2[:, index]


class IQLLearner:
    """Language-conditioned IQL. Build with :meth:`of`."""

    def __init__(self, parts: _Parts, iql: IQLConfig, device: str | torch.device = "cpu"):
        iql.validate()
        self.iql = iql
        self.device = torch.device(device)
        self.policy = parts.policy
        self.critic_trunk = parts.critic_trunk.to(self.device)
        self.loss = parts.loss.to(self.device)  # its parameters, the policy's among them
        self.critic_in_keys = parts.critic_in_keys
        self._gripper_weights = parts.gripper_weights
        self.shared_trunk = parts.shared_trunk
        self.loss.make_value_estimator(gamma=iql.gamma)
        self.target_updater = SoftUpdate(self.loss, tau=iql.polyak)
        # each parameter once (a group's all-reduce packs their gradients in this order)
        self._params = list({id(p): p for p in [*self.loss.parameters(),
                                                 *self.critic_trunk.parameters()]}.values())
        # fused: one kernel over all parameters instead of a loop of small ones (CPU too)
        self.optimizer = torch.optim.AdamW(self._params, lr=iql.lr,
                                           weight_decay=iql.weight_decay, fused=True)
        self.step = 0
        self._overlap = None  # a group's gradient sum, made at the first group update
        self._halves: ThreadPoolExecutor | None = None  # see run_halves_in_parallel
        self._training: bool | None = None  # the networks' mode, once _mode has set it
        self._discrete = isinstance(self.loss, DiscreteIQLLoss)
        self._q_prefix = ("module",) if self._discrete else ("module", "head")
        self._head_dropout = next(m.p for m in self.loss.value_network.modules()
                                  if isinstance(m, nn.Dropout))
        self._num_commands = (None if self._discrete
                              else self.loss.qvalue_network.module.num_commands)

    @classmethod
    def of(cls, scene: str | Scene, network: NetworkConfig, iql: IQLConfig,
           gripper_weights: tuple[float, ...] = (), device: str | torch.device = "cpu"
           ) -> IQLLearner:
        """Untrained networks for ``scene`` (a name or a Scene): its policy network and critic
        trunk under the heads and IQL loss of its action space; ``gripper_weights`` scale a
        gripper command's log-likelihood per class (see :func:`inverse_frequency_weights`);
        on ``device`` (batches are moved there, states come back on the CPU)."""
        scene = get_scene(scene) if isinstance(scene, str) else scene
        network.validate()
        if isinstance(scene.actions, MaskedDiscrete):
            return cls(_discrete_parts(scene, network, iql), iql, device)
        if isinstance(scene.actions, DeltaGripper):
            return cls(_delta_gripper_parts(scene, network, iql, gripper_weights), iql, device)
        raise TypeError(f"no IQL heads for the action space {type(scene.actions).__name__}")

    # --- training ---------------------------------------------------------------------------

    def _critic_features(self, td: TensorDict, grad: bool) -> torch.Tensor:
        inputs = [td[k] for k in self.critic_in_keys]
        with torch.set_grad_enabled(grad):
            return self.critic_trunk(*inputs)

    def _with_features(self, batch: TensorDict) -> TensorDict:
        td = batch.clone(recurse=False)
        td["critic_features"] = self._critic_features(batch, grad=True)
        td["next", "critic_features"] = self._critic_features(batch["next"], grad=False)
        return td

    def _on_device(self, batch: TensorDict) -> TensorDict:
        """``batch`` on the learner's device: through pinned memory, copied asynchronously
        (the update's first kernel waits for it on the same stream)."""
        if self.device.type == "cpu":
            return batch
        return batch.pin_memory().to(self.device, non_blocking=True)

    def losses(self, batch: TensorDict) -> dict[str, torch.Tensor]:
        """The three IQL loss terms on ``batch`` (differentiable): TorchRL's ``qvalue_loss``,
        ``value_loss`` and ``actor_loss``, computed together from plain tensors. Called one
        by one, TorchRL's three evaluate the target Q heads twice and V(s) twice (once with
        gradient, once without) and each clones the batch and swaps the heads' parameters into
        modules; here the trunk runs once on s and once on s', min Q_target(s, a) serves both
        the expectile and the advantage, the advantage's V(s) is the value loss's, detached,
        and the heads read their parameters where TorchRL keeps them (:func:`_hidden`,
        :func:`_chosen_output`). ``benchmarks/learner_speed.py`` measures the difference;
        without dropout the terms and their gradients equal TorchRL's, which
        ``tests/test_learner.py`` checks."""
        batch = self._on_device(batch)
        q_loss, v_loss, min_q_target, value, features = self._critic_terms(batch)
        log_prob = self._log_prob(batch, features) if self.shared_trunk else None
        return {"loss_qvalue": q_loss, "loss_value": v_loss,
                "loss_actor": self._actor_loss(batch, min_q_target.detach(), value.detach(),
                                               log_prob)}

    def _critic_terms(self, batch: TensorDict) -> tuple[torch.Tensor, ...]:
        """(Q loss, V loss, min Q_target(s, a), V(s), the trunk's features of s) of a batch on
        the device: the critic's half of :meth:`losses`."""
        loss = self.loss
        keys = self.critic_in_keys
        features = self.critic_trunk(*(batch[k] for k in keys))
        action = batch["action"]
        with torch.no_grad():
            next_features = self.critic_trunk(*(batch["next", k] for k in keys))
            reward, terminated = batch["next", "reward"], batch["next", "terminated"]
            next_value = self._value(next_features, loss.target_value_network_params)
            # TorchRL's TD(0): r + γ (1 - terminated) V(s')
            q_target = (reward.squeeze(-1) + loss.value_estimator.gamma
                        * (1.0 - terminated.squeeze(-1).float()) * next_value)
        # As TorchRL's losses do: the discrete one evaluates min Q_target(s, a) for the
        # expectile without gradient; the continuous one with it, which through the target
        # heads reaches the shared critic trunk (README, "Departures": kept until the kitchen
        # is revalidated without it)
        with torch.set_grad_enabled(not self._discrete):
            min_q_target = self._q(features, action,
                                   loss.target_qvalue_network_params).min(0).values
        q = self._q(features, action, loss.qvalue_network_params)  # [num Q heads, B]
        q_loss = distance_loss(q, q_target.expand_as(q), loss_function=loss.loss_function
                               ).sum(0).mean()
        value = self._value(features)
        v_loss = loss.loss_value_diff(min_q_target - value, loss.expectile).mean()
        return q_loss, v_loss, min_q_target, value, features

    def _q(self, features: torch.Tensor, action: torch.Tensor, params) -> torch.Tensor:
        """Q(s, a) of the data action under every Q head of ``params`` (the online or the
        target heads, [K, ...]): [K, B]."""
        w1, b1, norm_w, norm_b, w2, b2 = _head_tensors(params, self._q_prefix)
        if self._discrete:
            hidden = _hidden(features, w1, b1, norm_w, norm_b, self._head_dropout,
                             self.loss.qvalue_network.training)
            return _chosen_output(hidden, w2, b2, action.long())
        command = nn.functional.one_hot(action[..., 3].long(), self._num_commands)
        x = torch.cat([features, action[..., :3], command.to(features.dtype)], -1)
        hidden = _hidden(x, w1, b1, norm_w, norm_b, self._head_dropout,
                         self.loss.qvalue_network.training)
        return _chosen_output(hidden, w2, b2, None)

    def torchrl_losses(self, batch: TensorDict) -> dict[str, torch.Tensor]:
        """The same three terms from TorchRL's own ``qvalue_loss``, ``value_loss`` and
        ``actor_loss`` called one by one (1-step advantage only): the reference that
        :meth:`losses` is tested against and that ``benchmarks/learner_speed.py`` times."""
        td = self._with_features(self._on_device(batch))
        return {"loss_qvalue": self.loss.qvalue_loss(td)[0],
                "loss_value": self.loss.value_loss(td)[0],
                "loss_actor": self.loss.actor_loss(self._actor_td(td))[0]}

    def _actor_td(self, td: TensorDict) -> TensorDict:
        """What the actor loss reads: the critic features detached (the actor loss never
        trains the critic) and, with ``imitate = "successful"``, each row's weight."""
        actor_td = td.clone(recurse=False)
        actor_td["critic_features"] = td["critic_features"].detach()
        if self.iql.imitate == "successful" and "label_success" in td.keys():
            # TorchRL's weighted mean: sum(w * loss) / sum(w); offline rows always weigh 1
            actor_td["priority_weight"] = td["label_success"].float()
        return actor_td

    def _actor_loss(self, batch: TensorDict, min_q_target: torch.Tensor,
                    value: torch.Tensor, log_prob: torch.Tensor | None = None) -> torch.Tensor:
        """-exp(β·A) log π(a|s,z), A clipped at 100 and the rows reduced as TorchRL's actor
        loss does; A = min Q_target - V, or with ``advantage_steps = n > 1`` the n-step
        advantage. The policy has its own encoder (the actor loss never trains the critic);
        with ``imitate = "successful"`` rows of failed labels weigh
        0 (TorchRL's weighted mean: sum(w * loss) / sum(w); offline rows always weigh 1).
        ``log_prob``: log π(a|s,z), when it was computed elsewhere (another thread)."""
        log_prob = self._log_prob(batch) if log_prob is None else log_prob
        if self.iql.advantage_steps > 1:
            advantage = self._nstep_advantage(batch, value)
        else:
            advantage = min_q_target - value
        weight = torch.exp(advantage * self.loss.temperature).clamp_max(100)
        terms = -(weight * log_prob)
        if self.iql.imitate == "successful" and "label_success" in batch.keys():
            rows = batch["label_success"].to(terms.dtype)
            return (terms * rows).sum() / rows.sum()
        return terms.mean()

    def _log_prob(self, batch: TensorDict, features: torch.Tensor | None = None
                  ) -> torch.Tensor:
        """log π(a|s,z) of the data action: the masked categorical's (TorchRL's
        MaskedCategorical: masked logits at -inf, cross-entropy), or :class:`HybridAction`'s.
        With a shared trunk the policy reads ``features`` (the trunk's on s; computed here
        without gradient if not given), detached."""
        inputs = [batch[k] for k in self.critic_in_keys]
        if self.shared_trunk:
            if features is None:
                features = self._critic_features(batch, grad=False)
            inputs = [features.detach()]
        if self._discrete:
            logits = self.policy(*inputs).masked_fill(~batch["action_mask"], float("-inf"))
            log_prob = -nn.functional.cross_entropy(logits, batch["action"].long(),
                                                    reduction="none")
            return torch.where(torch.isfinite(log_prob), log_prob, float("-inf"))
        loc, scale, gripper_logits = self.policy(*inputs)
        return HybridAction(loc, scale, gripper_logits,
                            self._gripper_weights).log_prob(batch["action"])

    @torch.no_grad()
    def _nstep_advantage(self, batch: TensorDict, value: torch.Tensor) -> torch.Tensor:
        """A_n = nstep_return + nstep_discount * V(s_t+n) - V(s_t) (``value`` is V(s_t);
        ``batch`` holds the ("nstep", ·) observations)."""
        later = TensorDict({**batch["nstep"], "language": batch["language"]},
                           batch_size=batch.batch_size)
        value_later = self._value(self._critic_features(later, grad=False))
        return (batch["nstep_return"] + batch["nstep_discount"] * value_later - value).float()

    def _chosen_q(self, td: TensorDict, params) -> torch.Tensor:
        """Q(s, a) of the data action under each Q head's ``params`` (TorchRL's vmap over
        the heads): [num heads, B]."""
        loss = self.loss
        out = loss._vmap_qvalue_networkN0(
            td.select(*loss.qvalue_network.in_keys, strict=False), params
        )["state_action_value"]
        if out.shape[-1] == 1:  # continuous: Q(s, a) already
            return out.squeeze(-1)
        action = td["action"].long().unsqueeze(-1).expand(out.shape[0], -1, 1)
        return out.gather(-1, action).squeeze(-1)

    def _value(self, features: torch.Tensor, params=None) -> torch.Tensor:
        """V(s, z) from the critic's features under ``params`` (default: the online V head):
        [B]."""
        params = self.loss.value_network_params if params is None else params
        w1, b1, norm_w, norm_b, w2, b2 = (t.unsqueeze(0) for t in _head_tensors(params,
                                                                                 ("module",)))
        hidden = _hidden(features, w1, b1, norm_w, norm_b, self._head_dropout,
                         self.loss.value_network.training)
        return _chosen_output(hidden, w2, b2, None)[0]

    def update(self, batch: TensorDict, group=None) -> dict[str, float]:
        """One gradient step on ``batch``; returns the losses as floats. With ``group`` (a
        :class:`learner.group.GradientGroup`) ``batch`` is this rank's shard of the group's
        batch: the step is the one a single learner takes on the whole batch."""
        self._mode(training=True)
        if self._halves is not None and group is None:  # never with a shared trunk
            terms = self._halves_update(batch)
        else:
            terms = self.losses(batch)  # moves the batch to the device
            self.optimizer.zero_grad(set_to_none=True)
            if group is None:
                total = terms["loss_qvalue"] + terms["loss_value"] + terms["loss_actor"]
                self._check_finite(total, terms)
                total.backward()
            else:
                terms = self._group_backward(batch, terms, group)
        self.optimizer.step()
        self.target_updater.step()
        self.step += 1
        return {k: v.item() for k, v in terms.items()}

    def run_halves_in_parallel(self, enabled: bool = True) -> None:
        """Run the actor's and the critic's halves of every update on two threads. They share
        no parameter and no graph (the actor reads the critic's values detached), so their
        forward and backward passes can overlap: on a CPU, where one update's small kernels
        cannot use two cores (two intra-op threads were slower than one), two threads of
        one kernel stream each can. Dropout then draws from two generators seeded from torch's
        global one every update, so a seeded run stays reproducible (its masks differ from
        the one-thread update's). A group of learners keeps the one-thread update, and so
        does a shared trunk (:attr:`has_halves`)."""
        enabled = enabled and self.has_halves
        if enabled and self._halves is None:
            self._halves = ThreadPoolExecutor(1, thread_name_prefix="actor-half")
        elif not enabled and self._halves is not None:
            self._halves.shutdown()
            self._halves = None

    @property
    def has_halves(self) -> bool:
        """Whether the update has two independent halves: not with a shared trunk, whose
        actor reads the features the critic's half computes first."""
        return not self.shared_trunk

    def _halves_update(self, batch: TensorDict) -> dict[str, torch.Tensor]:
        """:meth:`losses` and their gradients with the actor's half on the second thread:
        log π(a|s,z) there while the critic's terms are computed here, then the actor's
        backward there while the critic's runs here."""
        batch = self._on_device(batch)
        seeds = torch.randint(2**62, (2,)).tolist()  # from the global generator: seeded runs
        actor_rng = torch.Generator().manual_seed(seeds[0])
        critic_rng = torch.Generator().manual_seed(seeds[1])

        def log_prob() -> torch.Tensor:
            with networks.dropout_generator(actor_rng):
                return self._log_prob(batch)

        pending = self._halves.submit(log_prob)
        with networks.dropout_generator(critic_rng):
            q_loss, v_loss, min_q_target, value, _ = self._critic_terms(batch)
            actor = self._actor_loss(batch, min_q_target.detach(), value.detach(),
                                     pending.result())
        terms = {"loss_qvalue": q_loss, "loss_value": v_loss, "loss_actor": actor}
        critic = q_loss + v_loss
        self._check_finite(critic + actor, terms)
        self.optimizer.zero_grad(set_to_none=True)
        backward = self._halves.submit(actor.backward)
        critic.backward()
        backward.result()
        return terms

    def _check_finite(self, total: torch.Tensor, terms: dict) -> None:
        if not torch.isfinite(total):
            values = ", ".join(f"{k}={v.item():.4g}" for k, v in terms.items())
            raise NonFiniteLossError(f"non-finite loss at update {self.step + 1} ({values})")

    def _actor_weight(self, batch: TensorDict) -> float:
        """The denominator of this shard's actor loss: TorchRL's weighted mean divides by the
        priority weights' sum (``imitate = "successful"``), its plain mean by the rows."""
        if self.iql.imitate == "successful" and "label_success" in batch.keys():
            return float(batch["label_success"].float().sum())
        return float(batch.batch_size[0])

    def _group_backward(self, batch: TensorDict, terms: dict, group) -> dict:
        """Gradients of this shard's share of the whole batch's loss, summed over the group.

        Every loss term is a mean over rows (the actor's a weighted one), so the whole batch's
        term is Σ_k share_k · term_k with share_k = this shard's rows (actor: weights) over
        the group's; the all-reduce of share-scaled gradients is then the whole batch's
        gradient. (DDP's equal average would be exact only for equal shares.) The sums run
        bucket by bucket while the backward pass goes on (:class:`OverlappedGradientSum`);
        the loss values are summed after them, so every rank sees the whole batch's losses
        and refuses a non-finite one together."""
        weight = self._actor_weight(batch)
        counts = group.all_reduce_sum(torch.tensor([float(batch.batch_size[0]), weight],
                                                   dtype=torch.float64, device=self.device))
        row_share = batch.batch_size[0] / float(counts[0])
        actor_share = weight / float(counts[1]) if counts[1] > 0 else 0.0
        scaled = {"loss_qvalue": terms["loss_qvalue"] * row_share,
                  "loss_value": terms["loss_value"] * row_share}
        local = scaled["loss_qvalue"] + scaled["loss_value"]
        if weight > 0:  # a shard without weighted rows adds nothing (its own mean is 0/0)
            scaled["loss_actor"] = terms["loss_actor"] * actor_share
            local = local + scaled["loss_actor"]
        values = torch.stack([scaled.get(k, torch.zeros((), device=self.device)).detach().float()
                              for k in ("loss_qvalue", "loss_value", "loss_actor")])
        if self._overlap is None or self._overlap.group is not group:  # a new group
            if self._overlap is not None:
                self._overlap.close()
            self._overlap = OverlappedGradientSum(group, self._params)
        values = self._overlap.backward(local, values)
        summed = dict(zip(("loss_qvalue", "loss_value", "loss_actor"), values.unbind(),
                          strict=True))
        self._check_finite(sum(summed.values()), summed)
        return summed

    # --- queries ----------------------------------------------------------------------------

    def _mode(self, training: bool) -> None:
        """Dropout on for updates, off for queries. TorchRL's loss keeps its networks out of
        its module tree, so each one is switched explicitly; only when the mode changes (a
        switch walks every submodule, which cost a worker's step more than its V query)."""
        if self._training is training:
            return
        for net in (self.loss.actor_network, self.loss.qvalue_network, self.loss.value_network,
                    self.critic_trunk):
            net.train(training)
        self._training = training

    @torch.no_grad()
    def critic_stats(self, batch: TensorDict) -> dict[str, float]:
        """Mean V, mean min-Q of the data action, and advantage statistics on ``batch``."""
        self._mode(training=False)
        td = self._with_features(self._on_device(batch))
        value = self._value(td["critic_features"])
        chosen = self._chosen_q(td, self.loss.qvalue_network_params).min(0).values
        advantage = chosen - value
        return {"value_mean": value.mean().item(), "q_mean": chosen.mean().item(),
                "advantage_mean": advantage.mean().item(),
                "advantage_std": advantage.std().item(),
                "advantage_positive_fraction": (advantage > 0).float().mean().item()}

    @torch.no_grad()
    def actor_row_terms(self, batch: TensorDict) -> dict[str, torch.Tensor]:
        """Per row of ``batch``, what the actor loss weighs: the advantage min Q_target - V,
        its weight exp(β·A) clipped at 100 (TorchRL's), V, and log π(a|s,z) of the data
        action; evaluation mode (``benchmarks/actor_loss_anatomy.py``)."""
        self._mode(training=False)
        batch = self._on_device(batch)
        td = self._with_features(batch)
        loss = self.loss
        with loss.actor_network_params.to_module(loss.actor_network):
            log_prob = loss.actor_network.get_dist(td).log_prob(td["action"])
        value = self._value(td["critic_features"])
        if self.iql.advantage_steps > 1:
            advantage = self._nstep_advantage(batch, value)
        else:
            advantage = (self._chosen_q(td, loss.target_qvalue_network_params).min(0).values
                         - value)
        terms = {"advantage": advantage, "value": value, "log_prob": log_prob,
                 "weight": torch.exp(advantage * loss.temperature).clamp_max(100)}
        return {k: v.cpu() for k, v in terms.items()}

    @torch.no_grad()
    def values(self, batch: TensorDict) -> torch.Tensor:
        """V(s, z) for each row of ``batch`` (observation keys and ``language``): [B]."""
        self._mode(training=False)
        return self._value(self._critic_features(self._on_device(batch), grad=False)).cpu()

    @property
    def obs_keys(self) -> tuple[str, ...]:
        """The observation keys, in the order the networks take them (then the language)."""
        return tuple(self.critic_in_keys[:-1])

    def state_values(self, obs: dict[str, torch.Tensor], language: torch.Tensor
                     ) -> torch.Tensor:
        """V(s, z) for each row of ``obs`` (the observation keys) and ``language``: [B]."""
        return self.values(TensorDict({**obs, "language": language}, batch_size=[len(language)]))

    @torch.no_grad()
    def policy_outputs(self, *inputs):
        """The policy network on ``inputs`` (its observation keys in order, then the
        language), in evaluation mode: discrete logits, or a DeltaGripper space's (loc, scale,
        gripper logits)."""
        self._mode(training=False)
        inputs = [x.to(self.device) for x in inputs]
        if self.shared_trunk:
            inputs = [self.critic_trunk(*inputs)]
        params = self.loss.actor_network_params
        with params.to_module(self.loss.actor_network):
            outputs = self.policy(*inputs)
        if self.device.type == "cpu":
            return outputs
        return (outputs.cpu() if torch.is_tensor(outputs)
                else type(outputs)(x.cpu() for x in outputs))

    # --- state ------------------------------------------------------------------------------

    def state_dict(self) -> dict:
        """Networks, optimiser and step, on the CPU (a checkpoint loads on any machine)."""
        return self._cpu({"loss": self.loss.state_dict(),
                          "critic_trunk": self.critic_trunk.state_dict(),
                          "optimizer": self.optimizer.state_dict(), "step": self.step})

    def load_state_dict(self, state: dict) -> None:
        self.loss.load_state_dict(state["loss"])
        self.critic_trunk.load_state_dict(state["critic_trunk"])
        if "optimizer" in state:  # a slim checkpoint (the shipped one) has none: fresh AdamW
            self.optimizer.load_state_dict(state["optimizer"])
        for group in self.optimizer.param_groups:  # this run's settings, not the saved ones
            group["lr"], group["weight_decay"] = self.iql.lr, self.iql.weight_decay
        self.step = int(state["step"])

    # what a rollout worker acts with and queries: π and V(s, z) (on the critic trunk); the Q
    # heads and their targets (two fifths of the loss's weights) stay with the learner
    def acting_state(self) -> dict:
        """What a rollout worker needs to act and to query V (:func:`learner.acting.
        acting_state_of`: the policy, the critic trunk and the V head as plain module states;
        no Q heads, no optimiser); CPU tensors (what is published goes to CPU workers)."""
        return self._cpu(acting_state_of({"loss": self.loss.state_dict(),
                                          "critic_trunk": self.critic_trunk.state_dict(),
                                          "step": self.step}))

    def _cpu(self, state: dict) -> dict:
        return state if self.device.type == "cpu" else _on_cpu(state)

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self._params)

