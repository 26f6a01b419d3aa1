"""The BOSS loop on a scripted tiny run: the expert stands in for the policy, a scripted LLM
for the language model, so chains, relabelled records and library growth are exact."""

import pytest
import torch
from support import HEAT_MUG, PICK_MUG, Scripted, bootstrapper, learner_settings, run_episodes
from tiny import HOUSEHOLD_PRETRAIN_UPDATES

from boss.bootstrap import Bootstrapper
from boss.config import BootstrapConfig, CICConfig
from boss.envs.scene import get_scene, scene_of
from boss.episode import Episode, Label, Segment, labelled_transitions, relabel
from boss.library import LibrarySkill, SkillLibrary

PROMPTS = get_scene("household").prompt_context()

PLACE_MUG = "Place the mug on the dining table in the kitchen."


def test_initial_library_is_the_floorplans_primitives():
    library = SkillLibrary.initial("unseen-0")
    assert len(library.skills) == 35 and library.version == 0
    assert not any(s.is_composite for s in library.skills)
    composite = LibrarySkill("Heat the mug.", (), (PICK_MUG, HEAT_MUG))
    assert library.add(composite) and library.version == 1
    assert not library.add(composite)  # same name
    assert not library.add(LibrarySkill("Warm a mug.", (), (PICK_MUG, HEAT_MUG)))  # same chain
    assert library.version == 1 and len(library.skills) == 36


def test_relabelling_gives_primitive_concatenation_and_summary_records():
    episode = Episode("unseen-0", [PICK_MUG, HEAT_MUG],
                      [Segment(PICK_MUG, 0, 7, True), Segment(HEAT_MUG, 7, 19, True)],
                      [], [], [], [])
    assert relabel(episode, "Heat the mug.") == [
        Label(PICK_MUG, 0, 7, (6,), "primitive", True),
        Label(HEAT_MUG, 7, 19, (18,), "primitive", True),
        Label(f"{PICK_MUG} {HEAT_MUG}", 0, 19, (6, 18), "concatenation", True),
        Label("Heat the mug.", 0, 19, (6, 18), "summary", True),
    ]
    # the attempted chain is data too: reward for the completed primitive, not terminal
    failed = Episode("unseen-0", [PICK_MUG, HEAT_MUG],
                     [Segment(PICK_MUG, 0, 7, True), Segment(HEAT_MUG, 7, 47, False)],
                     [], [], [], [])
    assert relabel(failed, "Heat the mug.") == [
        Label(PICK_MUG, 0, 7, (6,), "primitive", True),
        Label(HEAT_MUG, 7, 47, (), "primitive", False),
        Label(f"{PICK_MUG} {HEAT_MUG}", 0, 47, (6,), "concatenation", False),
        Label("Heat the mug.", 0, 47, (6,), "summary", False)]
    # a composite first skill that failed half-way: no second skill was tried, no chain label
    composite = Episode("unseen-0", ["Heat the mug."],
                        [Segment(PICK_MUG, 0, 7, True), Segment(HEAT_MUG, 7, 47, False)],
                        [], [], [], [])
    assert relabel(composite, None) == [Label(PICK_MUG, 0, 7, (6,), "primitive", True),
                                        Label(HEAT_MUG, 7, 47, (), "primitive", False)]


def _rows(episode, kind):
    label = next(lab for lab in episode.labels if lab.kind == kind)
    rows = labelled_transitions(episode, label, language_id=0)
    return (rows["next"]["reward"][:, 0].nonzero()[:, 0].tolist(),
            rows["next"]["terminated"][:, 0].nonzero()[:, 0].tolist(),
            rows["next"]["done"][:, 0].nonzero()[:, 0].tolist(), label.end - label.start)


def test_exact_records_of_a_good_chain_a_failed_second_skill_and_a_failed_composite():
    names = {(PICK_MUG, HEAT_MUG): "Heat the mug."}
    script = Scripted(PICK_MUG, {PICK_MUG: HEAT_MUG}, names)
    (good,) = run_episodes(bootstrapper(script), 1)
    pick, heat = good.segments
    n = heat.end
    assert [(lab.kind, lab.language, lab.start, lab.end, lab.reward_steps, lab.success)
            for lab in good.labels] == [
        ("primitive", PICK_MUG, 0, pick.end, (pick.end - 1,), True),
        ("primitive", HEAT_MUG, pick.end, n, (n - 1,), True),
        ("concatenation", f"{PICK_MUG} {HEAT_MUG}", 0, n, (pick.end - 1, n - 1), True),
        ("summary", "Heat the mug.", 0, n, (pick.end - 1, n - 1), True)]
    assert _rows(good, "summary") == ([pick.end - 1, n - 1], [n - 1], [n - 1], n)

    script = Scripted(PICK_MUG, {PICK_MUG: HEAT_MUG}, names, act_expertly={PICK_MUG})
    boss = bootstrapper(script)
    (bad,) = run_episodes(boss, 1)
    pick, heat = bad.segments
    assert not heat.success and heat.end - heat.start == 40 and bad.length == heat.end
    assert [(lab.kind, lab.reward_steps, lab.success) for lab in bad.labels] == [
        ("primitive", (pick.end - 1,), True), ("primitive", (), False),
        ("concatenation", (pick.end - 1,), False), ("summary", (pick.end - 1,), False)]
    # reward for the completed pick-up, an episode end but no terminal state
    assert _rows(bad, "summary") == ([pick.end - 1], [], [bad.length - 1], bad.length)
    assert script.summarize_calls == [[PICK_MUG, HEAT_MUG]]
    assert bad.added_skill is None and boss.library.version == 0  # growth stays success-only

    library = SkillLibrary.initial("unseen-0")
    mug = {s.text: s for s in library.skills}
    library.add(LibrarySkill("Heat the mug.", mug[PICK_MUG].primitives + mug[HEAT_MUG].primitives,
                             (PICK_MUG, HEAT_MUG)))
    script = Scripted("Heat the mug.", {}, {}, act_expertly={PICK_MUG})
    (composite,) = run_episodes(bootstrapper(script, library=library), 1)
    assert composite.chain == ["Heat the mug."] and composite.outcome == "failure"
    assert [(lab.kind, lab.language, lab.success) for lab in composite.labels] == [
        ("primitive", PICK_MUG, True), ("primitive", HEAT_MUG, False)]
    assert script.propose_calls == [] and script.summarize_calls == []


def test_paper_growth_adds_attempted_chains_to_the_library():
    script = Scripted(PICK_MUG, {PICK_MUG: HEAT_MUG}, {(PICK_MUG, HEAT_MUG): "Heat the mug."},
                      act_expertly={PICK_MUG})
    boss = bootstrapper(script, add_only_successful_chains=False)
    (episode,) = run_episodes(boss, 1)
    assert episode.outcome == "failure" and episode.added_skill == "Heat the mug."
    added = boss.library.skills[-1]
    assert added.annotations == (PICK_MUG, HEAT_MUG) and len(added.primitives) == 2


def test_scripted_run_chains_relabels_and_grows_the_library():
    script = Scripted(PICK_MUG, {PICK_MUG: HEAT_MUG, HEAT_MUG: PLACE_MUG},
                      {(PICK_MUG, HEAT_MUG): "Heat the mug.",
                       (PICK_MUG, HEAT_MUG, PLACE_MUG): "Put a hot mug on the dining table."})
    boss = bootstrapper(script)
    offered_first = _propose_texts(script)
    boss.propose = script.propose
    (first,) = run_episodes(boss, 1)
    assert first.chain == [PICK_MUG, HEAT_MUG] and first.outcome == "success"
    assert [s.annotation for s in first.segments] == [PICK_MUG, HEAT_MUG]
    pick, heat = first.segments
    assert pick.start == 0 and pick.end == heat.start and heat.end == first.length
    assert first.rewards.count(1.0) == 2 and first.episode_return == 2.0
    assert first.rewards[pick.end - 1] == 1.0 and first.rewards[heat.end - 1] == 1.0
    assert script.propose_calls == [[PICK_MUG]] and script.summarize_calls == [[PICK_MUG,
                                                                               HEAT_MUG]]
    assert first.added_skill == "Heat the mug." and boss.library.version == 1
    composite = boss.library.skills[-1]
    assert composite.annotations == (PICK_MUG, HEAT_MUG) and len(composite.primitives) == 2
    # next episode: the value function now prefers the composite; the LLM is shown the
    # primitives that were executed (the paper's prompt), not the composite's name
    script.first = "Heat the mug."
    offered = _propose_texts(script)
    boss.propose = script.propose
    (second,) = run_episodes(boss, 1)
    assert script.propose_calls[-1] == [PICK_MUG, HEAT_MUG]
    # every primitive is in the prompt (one prompt prefix for all proposals); the one just
    # executed is removed from the answer instead
    assert HEAT_MUG in offered[0] and offered[0] == offered_first[0]
    assert second.chain == ["Heat the mug.", PLACE_MUG] and second.outcome == "success"
    assert [s.annotation for s in second.segments] == [PICK_MUG, HEAT_MUG, PLACE_MUG]
    assert second.episode_return == 3.0 and boss.library.version == 2
    assert boss.library.skills[-1].text == "Put a hot mug on the dining table."
    assert len(boss.library.skills[-1].primitives) == 3
    assert second.first_skill_probs["Heat the mug."] > 0.99


def test_first_skill_diagnostics_measure_mass_on_skills_the_expert_can_complete():
    script = Scripted(PICK_MUG, {PICK_MUG: HEAT_MUG}, {(PICK_MUG, HEAT_MUG): "Heat the mug."})
    (episode,) = run_episodes(bootstrapper(script), 1)
    first = episode.first_skill
    assert first.completable[PICK_MUG] and not first.completable[
        "Set the apple slice down on the counter."]  # there is no slice at the start
    feasible = [t for t, ok in first.completable.items() if ok]
    assert first.feasible_mass == pytest.approx(
        sum(episode.first_skill_probs[t] for t in feasible), abs=1e-4)
    assert first.feasible_mass > 0.99  # the values single out the mug, which can be picked up
    uniform = len(feasible) / len(first.completable)
    assert first.feasible_mass_by_rule["uniform"] == pytest.approx(uniform, abs=1e-4)
    assert first.values[PICK_MUG] == 1.0


def test_failed_chains_are_stored_but_not_added_to_the_library():
    script = Scripted(PICK_MUG, {}, {}, act_expertly=False)
    boss = bootstrapper(script)
    (episode,) = run_episodes(boss, 1)
    assert episode.outcome == "failure" and episode.length == 40
    assert episode.labels == [Label(PICK_MUG, 0, 40, (), "primitive", False)]
    assert script.summarize_calls == [] and boss.library.version == 0


def test_boss_rand_draws_the_next_skill_without_the_llm():
    script = Scripted(PICK_MUG, {}, {("x",): "y"})
    script.names = type("AnyName", (dict,), {"__missing__": lambda self, k: "A named chain."})()
    boss = bootstrapper(script, next_skill="random")
    (episode,) = run_episodes(boss, 1)
    assert script.propose_calls == [] and len(episode.chain) == 2
    assert episode.chain[1] in SkillLibrary.initial("unseen-0").texts


def test_labelled_transitions_match_the_replay_layout():
    script = Scripted(PICK_MUG, {PICK_MUG: HEAT_MUG}, {(PICK_MUG, HEAT_MUG): "Heat the mug."})
    (episode,) = run_episodes(bootstrapper(script, max_chain_skills=2), 1)
    label = episode.labels[-1]  # the summary over both primitives
    rows = labelled_transitions(episode, label, language_id=7, history=2)
    n = label.end - label.start
    assert rows["view"].shape[:2] == (n, 2) and rows["next"]["view"].shape[:2] == (n, 2)
    assert rows["next"]["reward"].sum() == 2 and rows["next"]["done"][-1] and \
        rows["next"]["terminated"][-1] and not rows["next"]["done"][:-1].any()
    assert torch.equal(rows["view"][0, 0], rows["view"][0, 1])  # history starts at the label
    assert torch.equal(rows["next"]["view"][0, 1], rows["view"][1, 1])
    assert (rows["language_id"] == 7).all() and rows["action_mask"][
        torch.arange(n), rows["action"]].all()
    assert (rows["label_success"] == 1).all()
    failed = Label(label.language, label.start, label.end, label.reward_steps, label.kind, False)
    assert (labelled_transitions(episode, failed, 7)["label_success"] == 0).all()


def test_config_is_validated():
    with pytest.raises(ValueError, match="next_skill"):
        BootstrapConfig(next_skill="planner").validate()


def test_oracle_practises_the_evaluation_tasks_in_their_true_order_without_an_llm():
    from boss.envs.household.tasks import suite_floorplan

    tasks = {t.instruction: t for t in suite_floorplan("unseen-0").tasks}
    script = Scripted(PICK_MUG, {}, {})
    boss = bootstrapper(script, next_skill="oracle", max_chain_skills=2)
    episodes = run_episodes(boss, 4, max_steps=4000)
    assert script.propose_calls == [] and script.summarize_calls == []
    assert boss.library.version == 0
    assert any(tasks[e.task].length > 2 for e in episodes)  # the chain cap does not apply
    for episode in episodes:
        task = tasks[episode.task]
        assert episode.chain == list(task.primitives) and episode.outcome == "success"
        assert episode.summary is None and episode.added_skill is None
        assert episode.first_skill_probs[task.primitives[0]] == 1.0
        instruction = episode.labels[-1]
        completions = tuple(s.end - 1 for s in episode.segments)
        assert instruction == Label(task.instruction, 0, episode.length, completions,
                                    "instruction", True)
        assert [lab.kind for lab in episode.labels].count("concatenation") == (task.length > 1)


def test_a_failed_oracle_episode_is_labelled_with_its_instruction_but_not_terminal():
    script = Scripted(PICK_MUG, {}, {}, act_expertly=False)
    boss = bootstrapper(script, next_skill="oracle")
    (episode,) = run_episodes(boss, 1)
    assert episode.outcome == "failure" and episode.length == 40
    assert episode.labels == [Label(episode.chain[0], 0, 40, (), "primitive", False),
                              Label(episode.task, 0, 40, (), "instruction", False)]
    rows = labelled_transitions(episode, episode.labels[-1], language_id=0)
    assert rows["next"]["done"][-1] and not rows["next"]["terminated"].any()


def test_the_real_llm_proposes_and_names_chains_in_the_loop():
    from boss.bootstrap import llm_callables
    from boss.config import LLMConfig
    from llm_service.service import LLMService

    script = Scripted(PICK_MUG, {}, {})
    script.propose, script.summarize = llm_callables(
        LLMService(prompts=PROMPTS, config=LLMConfig(model="smollm2-135m", num_samples=3)))
    boss = bootstrapper(script)
    (episode,) = run_episodes(boss, 1)
    assert episode.chain[0] == PICK_MUG and len(episode.chain) == 2
    proposal = episode.llm_transcripts[0]
    assert proposal["operation"] == "propose" and len(proposal["samples"]) == 3
    # the second skill was attempted, so the chain is named whether it succeeded or not
    assert episode.summary and episode.llm_transcripts[1]["operation"] == "summarize"
    assert episode.summary in [lab.language for lab in episode.labels]


def _random_chaining_with(online, max_steps_per_primitive: int = 40) -> Bootstrapper:
    """BOSS-Rand on two households, acting with ``online``'s policy and library."""
    from boss.bootstrap import learner_callables, no_llm_callables
    from boss.models.language import LanguageEmbedder, LanguageTable, default_cache_dir

    table = LanguageTable(LanguageEmbedder(default_cache_dir()))
    policy_logits, values = learner_callables(online.trainer.learner)
    propose, summarize = no_llm_callables()
    env = scene_of("unseen-0").skill_env("unseen-0", 2, max_steps_per_primitive)
    return Bootstrapper(BootstrapConfig(floorplan="unseen-0", next_skill="random"), env,
                        online.library_snapshot(), policy_logits, values, table.lookup, propose,
                        summarize)


def test_practise_in_one_process_stores_relabelled_data_and_trains_after_the_warmup(
        household_checkpoint):
    from boss.bootstrap import practise
    from learner.online import OnlineLearner

    online = OnlineLearner(household_checkpoint, None, SkillLibrary.initial("unseen-0"),
                           learner_settings(updates_per_episode=3, warmup_episodes=2))
    boss = _random_chaining_with(online)
    seen = []
    counters = practise(boss, online, num_env_steps=200,
                        on_episode=lambda episode, index, steps: seen.append(episode))
    stats = online.stats()
    assert counters["episodes"] == stats["episodes"] == len(seen) >= 3
    assert stats["updates"] == 3 * (len(seen) - 2) == (
        online.trainer.learner.step - HOUSEHOLD_PRETRAIN_UPDATES)
    assert stats["policy_version"] == len(seen) - 2  # no new weights during the warm-up
    assert len(online.trainer.replay.online) == sum(lab.end - lab.start for e in seen
                                            for lab in e.labels)
    assert counters["env_steps"] >= 200
    assert 0 < stats["first_skill/feasible_mass"] <= 1
    assert stats["first_skill/feasible_mass_uniform"] == pytest.approx(28 / 35, abs=0.02)


def test_the_online_learner_is_seeded_so_the_same_episodes_train_the_same_weights(
        household_checkpoint):
    from learner.online import OnlineLearner

    def trained(seed: int, episodes, drawn_before: int):
        torch.rand(drawn_before)  # what else the process drew before must not matter
        online = OnlineLearner(household_checkpoint, None, SkillLibrary.initial("unseen-0"),
                               learner_settings(updates_per_episode=3, warmup_episodes=1,
                                                seed=seed))
        for episode in episodes:
            online.ingest(episode)
        return online.trainer.learner.state_dict()["loss"]  # every network's weights

    first = OnlineLearner(household_checkpoint, None, SkillLibrary.initial("unseen-0"),
                          learner_settings(updates_per_episode=0))
    episodes = run_episodes(_random_chaining_with(first), 3)
    a, b = trained(0, episodes, drawn_before=1), trained(0, episodes, drawn_before=7)
    other = trained(1, episodes, drawn_before=1)
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not all(torch.equal(a[k], other[k]) for k in a)


def test_practise_with_the_async_learner_trains_what_the_ratio_asks_and_publishes_versions(
        household_checkpoint):
    from boss.bootstrap import practise
    from learner.online import OnlineLearner

    published = []
    online = OnlineLearner(household_checkpoint, None, SkillLibrary.initial("unseen-0"),
                           learner_settings(updates_per_episode=3, warmup_episodes=2,
                                            mode="async"),
                           publish=lambda state: published.append(state) or len(published))
    boss = _random_chaining_with(online)
    seen, versions = [], []
    practise(boss, online, num_env_steps=200, load_weights=versions.append,
             on_episode=lambda episode, index, steps: seen.append(episode))
    stats = online.finish()
    limiter = online.trainer.limiter
    # the limiter counts trained episodes (every one after the warm-up) and updates, 3 per
    # episode; after finish the learner has done exactly what the ratio asks, never more
    assert (limiter.unit, limiter.samples_per_insert) == ("episodes", 3.0)
    trained = len(seen) - 2
    assert limiter.inserts == trained and limiter.error == 0
    assert stats["updates"] == limiter.samples == 3 * trained == (
        online.trainer.learner.step - HOUSEHOLD_PRETRAIN_UPDATES)
    assert stats["updates_per_trained_episode"] == 3.0
    # a version every 3 updates, and one for the rest at the end; each published once
    assert stats["policy_version"] == -(-stats["updates"] // 3) == len(published) - 1
    assert online.weights_if_newer(stats["policy_version"] - 1) == (
        stats["policy_version"], len(published))
    assert stats["learner_mode"] == "async"


def test_the_async_learner_keeps_its_ratio_when_episodes_grow_longer(household_checkpoint):
    """Episodes that grow longer after the warm-up (chains lengthen as practice goes on) get
    the same updates each: a ratio derived from the warm-up's rows per episode would have
    given the longer ones more."""
    from boss.bootstrap import practise
    from learner.online import OnlineLearner

    collector = OnlineLearner(household_checkpoint, None, SkillLibrary.initial("unseen-0"),
                              learner_settings(updates_per_episode=0))
    short, long = [], []  # primitives that time out after 6 steps, then after 40
    practise(_random_chaining_with(collector, 6), collector, num_env_steps=24,
             on_episode=lambda episode, index, steps: short.append(episode))
    practise(_random_chaining_with(collector, 40), collector, num_env_steps=320,
             on_episode=lambda episode, index, steps: long.append(episode))
    collector.finish()

    def rows(episodes):
        return sum(lab.end - lab.start for e in episodes for lab in e.labels) / len(episodes)

    warmup = 2
    growing = short[:warmup] + long
    assert len(long) >= 4 and rows(long) > 3 * rows(short[:warmup]), (
        "the test needs episodes that grow longer")
    online = OnlineLearner(household_checkpoint, None, SkillLibrary.initial("unseen-0"),
                           learner_settings(updates_per_episode=3, warmup_episodes=warmup,
                                            mode="async"))
    for episode in growing:
        online.ingest(episode)
    stats = online.finish()
    assert stats["episodes"] == warmup + len(long)
    assert stats["updates"] == 3 * len(long)
    assert stats["updates_per_trained_episode"] == 3.0


def test_the_async_learner_counts_concurrent_ingests_and_resumes_a_limiter_that_waits(
        household_checkpoint, tmp_path):
    """Episodes stored by concurrent ingests (Ray runs them in threads) while the first one
    creates the limiter are all counted; a run resumed with more inserts than the band allows
    starts training before its first insert, so the ingest cannot wait forever."""
    import threading

    from boss.bootstrap import practise
    from learner.online import OnlineLearner

    def learner(samples_per_insert=None, resume_from=None):
        return OnlineLearner(household_checkpoint, None, SkillLibrary.initial("unseen-0"),
                             learner_settings(updates_per_episode=3, mode="async",
                                              samples_per_insert=samples_per_insert),
                             resume_from=resume_from)

    # the episodes come from a learner that does not train, so how many fit in the budget does
    # not hang on when a background update lands
    collector = OnlineLearner(household_checkpoint, None, SkillLibrary.initial("unseen-0"),
                              learner_settings(updates_per_episode=0))
    seen = []
    practise(_random_chaining_with(collector), collector, num_env_steps=360,
             on_episode=lambda episode, index, steps: seen.append(episode))
    collector.finish()
    assert len(seen) >= 5, f"the test needs 5 episodes, practice gave {len(seen)}"
    online = learner(samples_per_insert=2.0)
    threads = [threading.Thread(target=online.ingest, args=(e,)) for e in seen[:4]]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=60)
    assert online.trainer.limiter.inserts == online.trainer.trained_rows == sum(
        lab.end - lab.start for e in seen[:4] for lab in e.labels)
    online.finish()
    online.trainer.limiter.inserts += 200  # as if saved while ingests had run ahead of the learner
    assert not online.trainer.limiter.can_insert()
    online.save(tmp_path / "ckpt.pt")
    resumed = learner(resume_from=tmp_path / "ckpt.pt")
    done = threading.Thread(target=resumed.ingest, args=(seen[4],))
    done.start()
    done.join(timeout=60)
    assert not done.is_alive(), "the resumed ingest waited for samples nobody takes"
    stats = resumed.finish()
    assert stats["updates"] > online.trainer.updates and resumed.trainer.limiter.owed_samples() < 8


def _propose_texts(script):
    """Record the candidate texts each proposal was offered."""
    offered = []
    original = script.propose

    def propose(texts, chain):
        offered.append(list(texts))
        return original(texts, chain)

    script.propose = propose
    return offered


def _with_composite():
    library = SkillLibrary.initial("unseen-0")
    skills = {s.text: s for s in library.skills}
    library.add(LibrarySkill("Heat the mug.", skills[PICK_MUG].primitives +
                             skills[HEAT_MUG].primitives, (PICK_MUG, HEAT_MUG)))
    return library


def _observe(field: str, value):
    """Something a scripted run shows that the field should change, under ``value``
    (None: the default)."""
    config = {} if value is None else {field: value}
    proposals = {PICK_MUG: HEAT_MUG, HEAT_MUG: PICK_MUG}
    names = type("AnyName", (dict,), {"__missing__": lambda self, k: "A named chain."})()
    if field == "floorplan":
        (episode,) = run_episodes(bootstrapper(Scripted("-", {}, names, False), **config), 1)
        return episode.floorplan, episode.first_skill_probs.keys()
    if field in ("next_skill", "max_chain_skills"):
        script = Scripted(PICK_MUG, proposals, names)
        (episode,) = run_episodes(bootstrapper(script, **config), 1)
        return len(script.propose_calls), len(episode.chain)
    if field == "next_skill_primitives_only":
        script = Scripted(PICK_MUG, proposals, names)
        offered = _propose_texts(script)
        run_episodes(bootstrapper(script, library=_with_composite(), **config), 1)
        return "Heat the mug." in offered[0]
    if field == "repeat_next_skill":  # the LLM asks for the skill just done again
        script = Scripted(PICK_MUG, {PICK_MUG: PICK_MUG}, names)
        (episode,) = run_episodes(bootstrapper(script, **config), 1)
        return episode.chain[1] == PICK_MUG
    if field == "max_steps_per_primitive":
        (episode,) = run_episodes(bootstrapper(Scripted(PICK_MUG, {}, {}, False), **config), 1)
        return episode.length
    if field == "epsilon":
        (episode,) = run_episodes(bootstrapper(Scripted(PICK_MUG, proposals, names), **config),
                                  1)
        return episode.actions
    if field in ("first_skill_rule", "first_skill_temperature"):
        (episode,) = run_episodes(bootstrapper(Scripted(PICK_MUG, {}, {}, False), **config), 1)
        return round(episode.first_skill_probs[PICK_MUG], 4)
    if field == "add_only_successful_chains":
        script = Scripted(PICK_MUG, {PICK_MUG: HEAT_MUG}, names, act_expertly={PICK_MUG})
        boss = bootstrapper(script, **config)
        run_episodes(boss, 1)
        return boss.library.version
    if field == "cic":  # read by CIC practice (and its learner): episode length, skill width
        from boss.cic_practice import CICPractice

        loop_config = BootstrapConfig(next_skill="cic", **config)
        env = scene_of("unseen-0").skill_env("unseen-0", 1, 40)
        loop = CICPractice(loop_config, env, SkillLibrary.initial("unseen-0"),
                           lambda obs, skills: torch.zeros(len(skills),
                                                             env.action_mask().shape[1]))
        (episode,) = run_episodes(loop, 1)
        return episode.length, episode.skill.shape
    if field == "seed":  # flat values: the first skills are a uniform draw
        episodes = run_episodes(bootstrapper(Scripted("-", {}, {}, False), **config), 3,
                                max_steps=4000)
        return [e.chain[0] for e in episodes]
    raise AssertionError(f"no wiring check for BootstrapConfig.{field}")


NON_DEFAULT = {"floorplan": "unseen-1", "next_skill": "random", "max_chain_skills": 1,
               "next_skill_primitives_only": False, "max_steps_per_primitive": 10,
               "epsilon": 1.0, "first_skill_rule": "softmax", "first_skill_temperature": 3.0,
               "add_only_successful_chains": False, "repeat_next_skill": True, "seed": 1,
               "cic": CICConfig(skill_rollout_steps=7, skill_dim=8)}


def test_every_config_field_has_a_wiring_check():
    from dataclasses import fields

    assert set(NON_DEFAULT) == {f.name for f in fields(BootstrapConfig)}


@pytest.mark.parametrize("field", sorted(NON_DEFAULT))
def test_each_non_default_config_field_changes_the_run(field):
    default = _observe(field, None)
    changed = _observe(field, NON_DEFAULT[field])
    assert changed != default, (field, default)


def test_view_settings_flow_from_the_dataset_to_the_checkpoint_bootstrapping_and_evaluation(
        tmp_path, monkeypatch):
    from actors.rollout import RolloutWorker
    from boss import zero_shot
    from boss.config import IQLConfig, NetworkConfig, PretrainConfig, TaskEvalConfig
    from boss.envs.household import plugin as household_plugin
    from boss.envs.household.dataset import generate_dataset
    from boss.envs.household.spec import DatasetConfig
    from learner.checkpoint import evaluate_checkpoint, load_learner
    from learner.online import OnlineLearner
    from learner.pretrain import pretrain

    generate_dataset(tmp_path / "ds", DatasetConfig(num_trajectories=24, num_parallel_envs=8,
                                                    view_size=5, view_centered=True))
    pretrain(tmp_path / "ds", tmp_path / "pre", NetworkConfig(hidden=16, channels=4,
                                                              language_hidden=4, view_size=5),
             IQLConfig(batch_size=8), PretrainConfig(num_updates=1, num_threads=1),
             progress=False)
    checkpoint = tmp_path / "pre" / "checkpoints" / "latest.pt"
    assert load_learner(checkpoint)[1].observation.view_size == 5
    online = OnlineLearner(checkpoint, None, SkillLibrary.initial("unseen-0"),
                           learner_settings(updates_per_episode=1))
    threads = torch.get_num_threads()
    try:
        worker = RolloutWorker(0, BootstrapConfig(next_skill="random"), checkpoint, online,
                               None, tmp_path / "run", num_envs=1, frame_every=0)
    finally:
        torch.set_num_threads(threads)
    world = worker.practice.loop.env.world
    assert (world.view_size, world.view_centered) == (5, True)
    assert worker.practice.loop.env.observation(0)["view"].shape[:2] == (5, 5)
    seen = []

    class CapturedWorld(household_plugin.HouseholdWorld):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            seen.append((self.view_size, self.view_centered))

    monkeypatch.setattr(household_plugin, "HouseholdWorld", CapturedWorld)
    evaluate_checkpoint(checkpoint, zero_shot.evaluate_tasks,
                        TaskEvalConfig(episodes_per_task=1), embed=lambda t: torch.zeros(
                            len(t), 384))
    assert seen == [(5, True)]


def test_offline_and_online_rows_share_one_layout(household_dataset):
    from tensordict import TensorDict

    from boss.data.dataset import SkillDataset
    from boss.models.language import LanguageEmbedder, LanguageTable, default_cache_dir
    from learner.replay import MixedReplay

    dataset = SkillDataset.load(household_dataset)
    table = LanguageTable(LanguageEmbedder(default_cache_dir()))
    replay = MixedReplay(dataset, table, batch_size=8, history=2)
    script = Scripted(PICK_MUG, {PICK_MUG: HEAT_MUG}, {(PICK_MUG, HEAT_MUG): "Heat the mug."})
    (episode,) = run_episodes(bootstrapper(script), 1)
    label = episode.labels[-1]
    replay.extend_online(TensorDict(labelled_transitions(episode, label, 0, history=2),
                                    batch_size=[label.end - label.start]))
    batch = replay.sample()
    offline, online = batch[:4], batch[4:]
    for key in offline.keys(include_nested=True, leaves_only=True):
        assert offline[key].shape[1:] == online[key].shape[1:], key
        assert offline[key].dtype == online[key].dtype, key
    assert offline["view"].shape[1] == 2 and offline["next", "view"].shape[1] == 2


def test_a_checkpoint_with_a_renamed_setting_fails_with_one_line(household_checkpoint, tmp_path):
    from boss.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
    from learner.checkpoint import load_learner

    payload = load_checkpoint(household_checkpoint)
    config = payload["config"]
    config["network"]["width"] = config["network"].pop("hidden")
    save_checkpoint(tmp_path / "renamed.pt", payload["learner"], config)
    with pytest.raises(CheckpointError, match="unknown setting network.width") as err:
        load_learner(tmp_path / "renamed.pt")
    assert "\n" not in str(err.value)
    _, trained = load_learner(household_checkpoint)  # and a good one round-trips into dataclasses
    assert type(trained.network).__name__ == "NetworkConfig"
    assert trained.to_dict() == load_checkpoint(household_checkpoint)["config"]


def test_rows_a_worker_builds_are_the_rows_the_learner_would_build(household_checkpoint):
    """A rollout worker relabels its episodes (learner.rows.episode_rows) and sends the
    rows without the frames; the learner stores exactly what it would have built itself, and
    refuses rows built for another --advantage-steps once the frames are gone."""
    import copy

    from boss.bootstrap import practise
    from learner.online import OnlineLearner
    from learner.rows import episode_rows

    online = OnlineLearner(household_checkpoint, None, SkillLibrary.initial("unseen-0"),
                           learner_settings(updates_per_episode=0))
    seen = []
    practise(_random_chaining_with(online), online, num_env_steps=120,
             on_episode=lambda episode, index, steps: seen.append(episode))
    episode = max(seen, key=lambda e: len(e.labels))
    built_here = online.trainer.transitions(copy.deepcopy(episode))
    sent = copy.deepcopy(episode)
    sent.rows, sent.frames = episode_rows(sent, history=1), []
    from_worker = online.trainer.transitions(sent)
    assert len(from_worker) == len(built_here) == len(episode.labels)
    for a, b in zip(from_worker, built_here, strict=True):
        keys = set(a.keys(include_nested=True, leaves_only=True))
        assert keys == set(b.keys(include_nested=True, leaves_only=True))
        assert all(torch.equal(a[k], b[k]) for k in keys)
    other = copy.deepcopy(episode)
    other.rows = episode_rows(other, history=1, advantage_steps=3,
                              obs_keys=("view", "held", "direction"))
    other.frames = []
    with pytest.raises(ValueError, match="without rows this learner can store"):
        online.trainer.transitions(other)
