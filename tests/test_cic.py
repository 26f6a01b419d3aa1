"""CIC's objective (learner/cic.py): the contrastive loss and the k-nearest-neighbour reward
against numbers worked out by hand, the skill prior, and a discriminator that learns which
skill made a transition when the skill determines it."""

import io
import math

import pytest
import torch

from boss.cic_practice import sample_skills
from boss.config import CICConfig
from learner.cic import CICDiscriminator, CICObjective, contrastive_loss, knn_intrinsic_reward

SMALL = CICConfig(skill_dim=8, hidden=64, knn_k=4)


def test_the_contrastive_loss_is_the_cross_entropy_of_cosine_logits_over_temperature():
    # unit rows: q = (1, 0), (0, 1), (1, 1)/√2; k = (0.6, 0.8), (0, 1), (1, 0)
    query = torch.tensor([[2.0, 0.0], [0.0, 3.0], [1.0, 1.0]])
    key = torch.tensor([[3.0, 4.0], [0.0, 2.0], [5.0, 0.0]])
    r = 1 / math.sqrt(2)
    # cosines                    row 1: 0.6, 0, 1    row 2: 0.8, 1, 0    row 3: 1.4r, r, r
    # logits (/ 0.5)             row 1: 1.2, 0, 2    row 2: 1.6, 2, 0    row 3: 2.8r, 2r, 2r
    # -log softmax of the diagonal = log sum_j exp(logit_ij) - logit_ii
    row1 = math.log(math.exp(1.2) + math.exp(0.0) + math.exp(2.0)) - 1.2
    row2 = math.log(math.exp(1.6) + math.exp(2.0) + math.exp(0.0)) - 2.0
    row3 = math.log(math.exp(2.8 * r) + 2 * math.exp(2 * r)) - 2 * r
    loss, accuracy = contrastive_loss(query, key, temperature=0.5)
    assert loss.item() == pytest.approx((row1 + row2 + row3) / 3, rel=1e-6)
    # only row 2's own key has its row's largest logit (row 1: 2 > 1.2; row 3: 2.8r > 2r)
    assert accuracy.item() == pytest.approx(1 / 3)
    # the temperature divides the logits: at 1 they are the cosines themselves
    loss_t1, _ = contrastive_loss(query, key, temperature=1.0)
    row1_t1 = math.log(math.exp(0.6) + 1 + math.e) - 0.6
    row2_t1 = math.log(math.exp(0.8) + math.e + 1) - 1.0
    row3_t1 = math.log(math.exp(1.4 * r) + 2 * math.exp(r)) - r
    assert loss_t1.item() == pytest.approx((row1_t1 + row2_t1 + row3_t1) / 3, rel=1e-6)


def test_the_knn_reward_is_log_one_plus_the_mean_or_the_kth_nearest_distance():
    # four points on a line, 0, 1, 3 and 6 along the unit direction (0.6, 0.8): Euclidean
    # distances are the differences of those positions
    positions = torch.tensor([0.0, 1.0, 3.0, 6.0])
    points = positions[:, None] * torch.tensor([0.6, 0.8])
    # k = 2 nearest, the row itself (distance 0) included:  0 -> {0, 1}; 1 -> {0, 1};
    # 3 -> {0, 2}; 6 -> {0, 3}
    average = knn_intrinsic_reward(points, points, k=2, average=True)
    kth = knn_intrinsic_reward(points, points, k=2, average=False)
    assert average.tolist() == pytest.approx([math.log(1.5), math.log(1.5), math.log(2.0),
                                              math.log(2.5)], rel=1e-6)
    assert kth.tolist() == pytest.approx([math.log(2.0), math.log(2.0), math.log(3.0),
                                          math.log(4.0)], rel=1e-6)
    # a source row that is not in the batch: 5 -> distances 5, 4, 2, 1 -> {1, 2}
    outside = knn_intrinsic_reward(torch.tensor([[3.0, 4.0]]), points, k=2)
    assert outside.tolist() == pytest.approx([math.log(1 + 1.5)], rel=1e-6)


def test_a_rows_own_distance_is_exactly_zero_in_a_large_batch():
    # with k = 1 every row's nearest particle is itself: the reward is log(1 + 0) = 0, which
    # the matrix-product form of the distance would round to a small positive number
    points = torch.randn(300, 32, generator=torch.Generator().manual_seed(0)) * 10
    assert torch.equal(knn_intrinsic_reward(points, points, k=1), torch.zeros(300))


def test_a_batch_smaller_than_k_is_refused_with_a_message():
    with pytest.raises(ValueError, match="k = 12 needs a batch of at least 12 rows, got 5"):
        knn_intrinsic_reward(torch.zeros(5, 3), torch.zeros(5, 3), k=12)
    objective = CICObjective(feature_dim=6, config=CICConfig(skill_dim=8, hidden=16))
    with pytest.raises(ValueError, match="at least 12 rows, got 11"):
        objective.intrinsic_reward(torch.zeros(11, 6), torch.zeros(11, 6))


def test_skills_are_unit_rows_in_the_positive_orthant_and_reproducible():
    skills = sample_skills(500, 384, torch.Generator().manual_seed(7))
    assert skills.shape == (500, 384)
    assert torch.allclose(skills.norm(dim=1), torch.ones(500), atol=1e-5)
    assert (skills >= 0).all()
    again = sample_skills(500, 384, torch.Generator().manual_seed(7))
    other = sample_skills(500, 384, torch.Generator().manual_seed(8))
    assert torch.equal(skills, again) and not torch.equal(skills, other)
    # the direction is CIC's Uniform[0, 1]^d sample's; only the length is changed
    uniform = torch.rand(500, 384, generator=torch.Generator().manual_seed(7))
    assert torch.allclose(skills * uniform.norm(dim=1, keepdim=True), uniform, atol=1e-5)


def test_the_discriminator_embeds_s_and_s_prime_with_one_state_net_and_projects_skills():
    torch.manual_seed(0)
    net = CICDiscriminator(feature_dim=5, skill_dim=3, hidden=16)
    s, s_next, z = torch.randn(4, 5), torch.randn(4, 5), torch.randn(4, 3)
    query, key = net(s, s_next, z)
    expected = net.pred_net(torch.cat([net.state_net(s), net.state_net(s_next)], dim=1))
    assert torch.allclose(key, expected) and torch.allclose(query, net.skill_net(z))
    assert isinstance(net.skill_net, torch.nn.Sequential)
    identity = CICDiscriminator(feature_dim=5, skill_dim=3, hidden=16, skill_projection=False)
    assert torch.equal(identity(s, s_next, z)[0], z)
    with pytest.raises(ValueError, match=r"features must be \[B, 5\], got \[4, 6\]"):
        net(torch.randn(4, 6), torch.randn(4, 6), z)


def _transitions(n, w, generator):
    """(s, s', z) with s' = s + z W: the skill z [n, 8] from the prior determines the step
    from s [n, 16]."""
    features = torch.randn(n, w.shape[1], generator=generator)
    skills = sample_skills(n, w.shape[0], generator)
    return features, features + skills @ w, skills


def _train(w, num_updates=300, batch=64):
    """(held-out loss and accuracy before, after) ``num_updates`` contrastive updates on
    transitions s' = s + W z."""
    torch.manual_seed(0)
    g = torch.Generator().manual_seed(1)
    objective = CICObjective(w.shape[1], CICConfig(skill_dim=w.shape[0], hidden=64,
                                                   learning_rate=1e-3))
    held_out = _transitions(batch, w, g)

    def evaluate():
        with torch.no_grad():
            query, key = objective.discriminator(*held_out)
            loss, accuracy = contrastive_loss(query, key, objective.config.temperature)
        return loss.item(), accuracy.item()

    before = evaluate()
    for _ in range(num_updates):
        metrics = objective.update(*_transitions(batch, w, g))
    assert set(metrics) == {"cic_loss", "cic_accuracy"} and objective.step == num_updates
    return before, evaluate()


def test_the_discriminator_learns_which_skill_made_a_transition():
    torch.set_num_threads(1)
    chance_loss, chance_accuracy = math.log(64), 1 / 64  # all 64 logits of a row equal
    # prior skills are close to one another (all in the positive orthant), so W is large
    w = 4 * torch.randn(8, 16, generator=torch.Generator().manual_seed(3))
    (loss_before, accuracy_before), (loss_after, accuracy_after) = _train(w)
    assert accuracy_before < 5 * chance_accuracy
    assert accuracy_after > 0.8, (accuracy_before, accuracy_after)  # 0.98 when written
    assert loss_after < min(loss_before, chance_loss) - 1.0, (loss_before, loss_after)
    # the control: when s' does not depend on z there is nothing to learn
    _, (loss_control, accuracy_control) = _train(torch.zeros(8, 16))
    assert accuracy_control < 5 * chance_accuracy
    assert loss_control > chance_loss - 0.1


def test_the_reward_embedding_setting_chooses_what_the_entropy_is_measured_on():
    torch.manual_seed(0)
    s, s_next = torch.randn(20, 6), torch.randn(20, 6)
    shuffled = s[torch.randperm(20)]
    next_state = CICObjective(6, CICConfig(skill_dim=8, hidden=16, knn_k=3))
    torch.manual_seed(0)
    transition = CICObjective(6, CICConfig(skill_dim=8, hidden=16, knn_k=3,
                                           reward_embedding="transition"))
    reward = next_state.intrinsic_reward(s, s_next)
    assert reward.shape == (20,) and not reward.requires_grad and (reward > 0).all()
    # state_net(s') alone: s does not matter; g(s, s') reads it
    assert torch.equal(next_state.intrinsic_reward(shuffled, s_next), reward)
    assert not torch.allclose(transition.intrinsic_reward(shuffled, s_next),
                              transition.intrinsic_reward(s, s_next))
    # a cluster of k identical next states has no spread: reward log(1 + 0) = 0 there
    clustered = s_next.clone()
    clustered[:3] = clustered[0]
    crowded = next_state.intrinsic_reward(s, clustered)
    assert torch.equal(crowded[:3], torch.zeros(3)) and (crowded[3:] > 0).all()


def test_the_state_dict_round_trip_resumes_the_same_updates():
    g = torch.Generator().manual_seed(2)
    w = torch.randn(SMALL.skill_dim, 6, generator=g)
    batches = [_transitions(16, w, g) for _ in range(4)]
    torch.manual_seed(0)
    trained = CICObjective(6, SMALL)
    for batch in batches[:2]:
        trained.update(*batch)
    buffer = io.BytesIO()
    torch.save(trained.state_dict(), buffer)
    buffer.seek(0)
    torch.manual_seed(1)  # different initial weights, overwritten by the load
    resumed = CICObjective(6, SMALL)
    resumed.load_state_dict(torch.load(buffer, weights_only=True))
    assert resumed.step == 2
    for batch in batches[2:]:
        assert resumed.update(*batch) == trained.update(*batch)  # Adam's moments came along
    for a, b in zip(trained.discriminator.parameters(), resumed.discriminator.parameters(),
                    strict=True):
        assert torch.equal(a, b)
    with pytest.raises(ValueError, match="reads 6 features, this one 7"):
        CICObjective(7, SMALL).load_state_dict(trained.state_dict())


def test_bad_settings_are_refused_with_the_value():
    with pytest.raises(ValueError, match="temperature must be > 0, got 0"):
        CICObjective(4, CICConfig(temperature=0))
    with pytest.raises(ValueError, match="reward_embedding must be"):
        CICObjective(4, CICConfig(reward_embedding="state"))  # type: ignore[arg-type]
