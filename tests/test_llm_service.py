"""The LLM service's logic with a scripted language model (the real one is tested in
test_llm_integration.py): aggregation, thresholds, caching, summary validation, fallbacks."""

from pathlib import Path

import numpy as np
import pytest
from support import ExactMatchEmbedder, ScriptedLLM

from boss.config import LLMConfig
from boss.envs.household.prompt_examples import training_examples
from boss.envs.scene import get_scene
from llm_service.backends import Sample
from llm_service.matching import main_verb, with_verb_prefix
from llm_service.prompts import proposal_prompt, summary_prompt
from llm_service.service import LLMService, concatenation, valid_summary

PROMPTS = get_scene("household").prompt_context()

LIBRARY = ["Pick up the knife.", "Slice the tomato.", "Turn on the lamp.",
           "Put the knife in the drawer."]


def service(backend, **config):
    return LLMService(prompts=PROMPTS,
                      config=LLMConfig(**config), backend=backend, embedder=ExactMatchEmbedder())


def test_sampled_proposals_aggregate_token_probabilities_over_matches():
    llm = ScriptedLLM([("Slice the tomato.", 0.8), ("Slice the tomato with it.", 0.4),
                       ("Turn on the lamp.", 0.2), ("Sing a song.", 0.9)])
    answer = service(llm, num_samples=4, match_threshold=0.5, verb_prefix=False).propose(
        LIBRARY, ["Pick up the knife."])
    probs = dict(zip(LIBRARY, answer.value, strict=True))
    assert probs["Slice the tomato."] == pytest.approx((0.8 + 0.4) / 1.4)
    assert probs["Turn on the lamp."] == pytest.approx(0.2 / 1.4)
    assert sum(answer.value) == pytest.approx(1.0)
    samples = answer.transcript["samples"]
    assert [s["dropped"] for s in samples] == [None, None, None, "below_threshold"]
    assert answer.transcript["prompt_hash"] and not answer.transcript["cache_hit"]


def test_nothing_matching_falls_back_to_uniform():
    llm = ScriptedLLM([("Sing a song.", 0.9)])
    answer = service(llm, num_samples=3, match_threshold=0.9, verb_prefix=False).propose(
        LIBRARY, ["Pick up the knife."])
    assert answer.value == [0.25] * 4 and answer.transcript["fallback"] == "uniform"


def test_exact_mode_scores_every_skill_and_normalises():
    llm = ScriptedLLM(scores={"Slice the tomato.": -2.0, "Turn on the lamp.": -6.0})
    answer = service(llm, mode="exact", exact_scoring="sum").propose(
        LIBRARY, ["Pick up the knife."])
    best = max(zip(answer.value, LIBRARY, strict=True))[1]
    assert best == "Slice the tomato." and llm.score_calls == 1 and llm.sample_calls == 0
    assert sum(answer.value) == pytest.approx(1.0)
    assert len(answer.transcript["scores"]) == len(LIBRARY)


def test_pmi_scoring_subtracts_the_no_steps_prior_computed_once_per_library():
    def scores(prompt):
        if prompt.endswith("Steps:\n1."):  # nothing executed yet: the prior
            return {"Turn on the lamp.": -1.0, "Slice the tomato.": -5.0}
        return {"Turn on the lamp.": -1.5, "Slice the tomato.": -3.0}

    llm = ScriptedLLM(scores=scores)
    svc = service(llm, mode="exact")
    raw = service(ScriptedLLM(scores=scores), mode="exact", exact_scoring="sum")
    unscaled = raw.propose(LIBRARY, ["Pick up the knife."]).value
    assert max(zip(unscaled, LIBRARY, strict=True))[1] == "Turn on the lamp."
    first = svc.propose(LIBRARY, ["Pick up the knife."])
    assert max(zip(first.value, LIBRARY, strict=True))[1] == "Slice the tomato."
    assert llm.score_calls == 2 and not first.transcript["prior_cache_hit"]
    second = svc.propose(LIBRARY, ["Pick up the knife.", "Slice the tomato."])
    assert llm.score_calls == 3 and second.transcript["prior_cache_hit"]
    weights = {s["skill"]: s["weight"] for s in first.transcript["scores"]}
    assert weights["Slice the tomato."] == pytest.approx(2.0)


def test_repeated_requests_pool_fresh_draws_then_reuse_their_mean():
    llm = ScriptedLLM([("Slice the tomato.", 0.8)])
    svc = service(llm, num_samples=5, verb_prefix=False, proposal_pool=3)
    answers = [svc.propose(LIBRARY, ["Pick up the knife."]) for _ in range(4)]
    assert llm.sample_calls == 15  # three draws of five samples, then the pooled mean
    assert [a.transcript["cache_hit"] for a in answers] == [False, False, False, True]
    assert [a.transcript.get("pool_draws") for a in answers[:3]] == [1, 2, 3]
    assert answers[3].value == answers[2].value and answers[3].transcript["latency_ms"] == 0.0
    svc.propose(LIBRARY + ["Open the fridge."], ["Pick up the knife."])  # new library version
    assert llm.sample_calls == 20
    no_cache = service(ScriptedLLM([("Slice the tomato.", 0.8)]), num_samples=2,
                       answer_cache=False, verb_prefix=False)
    no_cache.propose(LIBRARY, ["x"])
    no_cache.propose(LIBRARY, ["x"])
    assert no_cache.backend.sample_calls == 4


class RandomLLM:
    """Samples one of ``choices`` (text, mean token probability) with fixed weights, from the
    seed it is given: a scripted model whose proposal distribution can be computed."""

    name = "random"

    def __init__(self, choices, weights):
        self.choices, self.weights = choices, weights
        self.sample_calls = 0

    def sample(self, prompt, max_tokens, temperature, seed=0):
        import math

        import numpy as np

        self.sample_calls += 1
        text, p = self.choices[np.random.default_rng(seed).choice(len(self.choices),
                                                                  p=self.weights)]
        return Sample(text, [math.log(p)] * 3)


def test_pooled_proposals_converge_to_the_papers_distribution_and_one_frozen_draw_does_not():
    """The paper draws N samples on every call and samples the next skill from their
    normalised token probabilities: its next-skill distribution is the mean of the per-call
    distributions. The pooled estimate approaches it; a single cached draw (the old
    behaviour) stays wherever its one draw landed."""
    import numpy as np

    choices = [("Slice the tomato.", 0.9), ("Turn on the lamp.", 0.3),
               ("Put the knife in the drawer.", 0.6), ("", 0.5)]
    weights = [0.4, 0.3, 0.2, 0.1]

    def llm_service(**config):
        return service(RandomLLM(choices, weights), num_samples=4, verb_prefix=False,
                       **config)

    paper = llm_service(answer_cache=False)
    per_call = np.array([paper.propose(LIBRARY, ["Pick up the knife."]).value
                         for _ in range(4000)])
    target = per_call.mean(axis=0)
    pooled = llm_service(proposal_pool=200)
    for _ in range(200):
        estimate = np.array(pooled.propose(LIBRARY, ["Pick up the knife."]).value)
    frozen = np.array(llm_service(proposal_pool=1).propose(LIBRARY, ["Pick up the knife."]).value)
    assert np.abs(estimate - target).max() < 0.03
    assert np.abs(frozen - target).max() > 3 * np.abs(estimate - target).max()
    # slice 0.4 * 0.9 > put away 0.2 * 0.6 > lamp 0.3 * 0.3; nothing says "pick up"
    assert target[1] > target[3] > target[2] > target[0] == 0


def test_every_sample_maps_to_its_nearest_skill_by_default_and_drops_are_counted():
    from learner.run_stats import ProposalCounts

    llm = ScriptedLLM([("Sing a song.", 0.9), ("", 0.5), ("Slice the tomato.", 0.4)])
    answer = service(llm, num_samples=3, verb_prefix=False).propose(LIBRARY, ["Pick up it."])
    samples = answer.transcript["samples"]
    assert [s["dropped"] for s in samples] == [None, "empty", None]
    assert answer.transcript["fallback"] is None and sum(answer.value) == pytest.approx(1.0)
    strict = service(ScriptedLLM([("Sing a song.", 0.9), ("", 0.5)]), num_samples=2,
                     verb_prefix=False, match_threshold=0.9).propose(LIBRARY, ["Pick up it."])
    assert strict.transcript["fallback"] == "uniform"
    counts = ProposalCounts()
    counts.add([answer.transcript, strict.transcript, {**answer.transcript, "cache_hit": True},
                {"operation": "summarize"}])
    assert (counts.answers, counts.fresh_calls, counts.samples, counts.samples_dropped_empty,
            counts.samples_dropped_below_threshold, counts.uniform_fallbacks) == (3, 2, 5, 2, 1, 1)


@pytest.mark.parametrize("text, chain, problem", [
    ("", ["a", "b"], "empty"),
    ("Pick up the knife.", ["Pick up the knife.", "Slice the tomato."], "a copy"),
    ("Cut a tomato. Then rest.", ["a", "b"], "more than one sentence"),
    ("Cut a tomato with the knife.", ["Pick up the knife.", "Slice the tomato."], None),
    ("Pick up the knife.", ["Pick up the knife."], None),  # one step: its own name is fine
])
def test_summary_validation(text, chain, problem):
    result = valid_summary(text, chain)
    assert (result is None) if problem is None else problem in result


def test_summary_retries_then_falls_back_and_says_which():
    chain = ["Pick up the knife.", "Slice the tomato."]
    good_on_retry = ScriptedLLM([("Pick up the knife.", 0.9), ("Slice a tomato.", 0.6)])
    answer = service(good_on_retry, summary_retries=2).summarize(chain)
    assert answer.value == "Slice a tomato." and answer.transcript["source"] == "llm_retry"
    hopeless = ScriptedLLM([("", 0.9)])
    answer = service(hopeless, summary_retries=1).summarize(chain)
    assert answer.value == concatenation(chain) == "Pick up the knife. Slice the tomato."
    assert answer.transcript["source"] == "fallback" and len(answer.transcript["attempts"]) == 2


def test_score_returns_one_loglik_per_candidate():
    llm = ScriptedLLM(scores={"Slice the tomato.": -1.5})
    answer = service(llm).score("Put a tomato slice on the table.", ["Pick up the knife."],
                                LIBRARY)
    assert answer.value[1] == -1.5 and len(answer.value) == 4


def test_bad_requests_are_rejected():
    svc = service(ScriptedLLM([("x", 0.5)]))
    with pytest.raises(ValueError, match="library is empty"):
        svc.propose([], ["Pick up the knife."])
    with pytest.raises(ValueError, match="executed chain"):
        svc.propose(LIBRARY, [])
    with pytest.raises(ValueError, match="mode must be"):
        LLMConfig(mode="guess").validate()


def test_no_generator_of_training_or_prompt_text_can_write_an_evaluation_instruction():
    from boss.envs.household.tasks import evaluation_suite
    from boss.envs.household.text_generators import generating_templates

    instructions = [t.instruction for entry in evaluation_suite() for t in entry.tasks]
    assert len(instructions) == 40
    assert {i: generating_templates(i) for i in instructions if generating_templates(i)} == {}
    # the check recognises what the generators really write
    examples = training_examples()
    assert all(generating_templates(e.task) for e in examples)
    assert all(generating_templates(step) for e in examples for step in e.steps)
    assert generating_templates("Put two books on the coffee table.") == [
        "Put two {objs} {prep} the {rec}."]


def test_verb_prefix_comes_from_the_parse():
    assert main_verb("Place the apple in the sink.") == "PLACE"
    assert main_verb("Pick up the apple from the sink.") == "PICK UP"
    assert main_verb("Turn the lamp on.") == "TURN ON"
    assert main_verb("Knife:") == ""
    assert with_verb_prefix("Chill the egg in the fridge.") == "CHILL: Chill the egg in the fridge."


def test_prompts_use_training_examples_only():
    from boss.envs.household.tasks import evaluation_suite, validation_suite
    examples = training_examples()
    assert len(examples) == 7 and all(len(e.steps) >= 2 for e in examples)
    # neither an evaluation floorplan's text nor val-0's, where settings are chosen
    evaluation_text = {p for entry in (*evaluation_suite(), *validation_suite())
                       for t in entry.tasks for p in (t.instruction, *t.primitives)}
    assert not {s for e in examples for s in (e.task, *e.steps)} & evaluation_text
    prompt = proposal_prompt(LIBRARY, ["Pick up the knife."], PROMPTS)
    assert prompt.endswith("Steps:\n1. Pick up the knife.\n2.")
    assert all(f"- {s}" in prompt for s in LIBRARY)
    assert summary_prompt(["a", "b"], PROMPTS).endswith("Steps:\n1. a\n2. b\nSummary:")
    assert training_examples() == examples  # fixed, so the prompt prefix stays cacheable


class HistoryContext:
    """A stand-in for the multi-sequence llama.cpp context: every sequence keeps the tokens of
    the cells it holds, and the next-token logits are a fixed function of the whole history
    (a hash), so a sequence fed after a wrong or missing share gives other logits. Eight
    tokens; token 7 ends a line."""

    vocab = 8

    def __init__(self, n_seq: int):
        self.cells = [dict() for _ in range(n_seq)]  # position -> token, per sequence
        self.fed_tokens = 0

    def _logits(self, seq: int) -> np.ndarray:
        history = tuple(self.cells[seq][p] for p in sorted(self.cells[seq]))
        rng = np.random.default_rng(abs(hash(history)) % 2**32)
        logits = rng.normal(0.0, 1.0, self.vocab).astype(np.float32)
        logits[7] -= 1.0 - 0.4 * len(history)  # lines end, sooner or later
        return logits

    def prompt(self, tokens, n_seq):
        for seq in range(n_seq):
            self.cells[seq] = dict(enumerate(tokens))
        return self._logits(0)

    def step(self, feed, position):
        for seq, token in feed:
            assert position not in self.cells[seq] and len(self.cells[seq]) == position
            self.cells[seq][position] = token
        self.fed_tokens += len(feed)
        return [self._logits(seq) for seq, _ in feed]

    def share(self, source, dest, start, end):
        assert end > start
        for position in range(start, end):
            self.cells[dest][position] = self.cells[source][position]


def test_samples_decoded_with_shared_prefixes_are_the_ones_decoded_apart():
    """Samples that drew the same tokens so far are decoded once (one sequence for the
    group, its cells shared when the group splits): every sample must draw exactly what it
    draws decoded on its own, with fewer tokens fed."""
    from llm_service.backends import decode_together

    prompt = [3, 1, 4, 1, 5]
    fed = {}
    for temperature in (0.6, 1.5):
        runs = {}
        for share in (True, False):
            context = HistoryContext(12)
            rngs = [np.random.default_rng(seed) for seed in range(12)]
            runs[share] = decode_together(context, prompt, rngs, 9, temperature,
                                          lambda token: token == 7,
                                          share_prefixes=share)
            fed[temperature, share] = context.fed_tokens
        assert runs[True] == runs[False]
        outs, logprobs = runs[True]
        assert len({tuple(o) for o in outs}) > 1  # really different samples
        assert all(len(lp) in (len(o), len(o) + 1) for o, lp in zip(outs, logprobs, strict=True))
        assert fed[temperature, True] < fed[temperature, False]
    assert fed[0.6, True] < fed[1.5, True]  # colder samples share more


def test_draw_token_samples_the_tempered_softmax_and_reports_the_raw_log_probability():
    from llm_service.backends import draw_token

    logits = np.array([0.0, 1.0, 2.0, -45.0, 1.5], np.float32)
    rng = np.random.default_rng(0)
    for temperature in (1.0, 0.5):
        draws = [draw_token(logits, temperature, rng) for _ in range(20_000)]
        freq = np.bincount([t for t, _ in draws], minlength=5) / len(draws)
        scaled = np.exp(logits.astype(np.float64) / temperature)
        assert np.abs(freq - scaled / scaled.sum()).max() < 0.012, (temperature, freq)
        raw = logits.astype(np.float64) - np.log(np.exp(logits.astype(np.float64)).sum())
        assert all(abs(lp - raw[t]) < 1e-5 for t, lp in draws[:50])
    assert draw_token(logits, 0.0, rng)[0] == 2
    # a uniform beyond the candidates near the best token falls back to the whole vocabulary
    flat = np.zeros(4, np.float32)
    flat[3] = -40.0
    always_last = type("Rng", (), {"random": lambda self: 1.0 - 1e-18})()
    assert draw_token(flat, 1.0, always_last)[0] == 3


def test_a_cut_vocabulary_keeps_named_frequent_latin_byte_and_special_tokens():
    from llm_service.vocabulary import RestrictedVocabulary, kept_token_ids

    # ids: 0 <pad> (control), 1 <unused0> (control), 2 <0x41> (byte), 3 "\n" (user-defined),
    # then normal pieces ranked by score
    tokens = ["<pad>", "<unused0>", "<0x41>", "\n", "\u2581the", "\u2581tomato", "\u2581sink",
              "\u0939", "a", "\u2581Remove"]
    types = np.array([3, 3, 6, 4, 1, 1, 1, 1, 1, 1])
    scores = np.array([0, 0, 0, 0, -1, -50, -40, -2, -60, -30], dtype=float)
    kept = kept_token_ids(tokens, types, scores, n_frequent=2, required=[5])
    # the two best-scored normal pieces (the, the Devanagari letter), the named tomato, the
    # Latin letter; every special but the unused placeholder
    assert kept.tolist() == [0, 2, 3, 4, 5, 7, 8]
    vocab = RestrictedVocabulary(Path("unused.gguf"), kept)
    assert vocab.to_restricted([4, 5, 0]) == [3, 4, 0]
    assert vocab.to_restricted([4, 6]) is None  # "sink" was cut
    assert vocab.to_restricted([99]) is None
    assert [vocab.to_full(i) for i in (3, 4, 0)] == [4, 5, 0]


def test_skill_texts_switch_sampling_to_the_cut_vocabulary_unless_turned_off():
    class CuttableLLM(ScriptedLLM):
        def __init__(self):
            super().__init__([("Slice the tomato.", 0.9)])
            self.restricted = None

        def restrict_sampling(self, texts, n_frequent):
            self.restricted = (texts, n_frequent)
            return 123

    backend = CuttableLLM()
    cut = LLMService(prompts=PROMPTS, config=LLMConfig(sample_vocab_frequent=64), backend=backend,
                     embedder=ExactMatchEmbedder(), skill_texts=LIBRARY)
    texts, n_frequent = backend.restricted
    assert n_frequent == 64 and cut.sample_vocabulary == 123
    # the prompts themselves (template and skills in their contexts) and each skill text
    assert any("Steps:" in t and LIBRARY[0] in t for t in texts)
    assert f" {LIBRARY[3]}" in texts
    off = CuttableLLM()
    LLMService(prompts=PROMPTS, config=LLMConfig(sample_vocab_frequent=-1), backend=off,
               embedder=ExactMatchEmbedder(), skill_texts=LIBRARY)
    untold = CuttableLLM()
    LLMService(prompts=PROMPTS, config=LLMConfig(), backend=untold, embedder=ExactMatchEmbedder())
    assert off.restricted is None and untold.restricted is None
    with pytest.raises(ValueError, match="sample_vocab_frequent"):
        LLMConfig(sample_vocab_frequent=-2).validate()
