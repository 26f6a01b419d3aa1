"""The Ray wrapper of the LLM service: answers pass through, failures become fallbacks."""

import os
import signal
import sys
import threading
import time

import pytest
import ray

from boss.config import LLMConfig
from boss.envs.scene import get_scene
from llm_service.actor import LLMPool, LLMUnavailable
from llm_service.backends import BackendError, Sample

PROMPTS = get_scene("household").prompt_context()

LIBRARY = ["Pick up the knife.", "Slice the tomato.", "Turn on the lamp."]


class Scripted:
    name = "scripted"

    def __init__(self, text="Slice the tomato.", delay_s=0.0, fail=False):
        self.text, self.delay_s, self.fail = text, delay_s, fail

    def sample(self, prompt, max_tokens, temperature, seed=0):
        time.sleep(self.delay_s)
        if self.fail:
            raise BackendError("the model server is down")
        return Sample(self.text, [-0.1, -0.2])

    def score(self, prompt, continuations):
        return [(-1.0, 2)] * len(continuations)


class WordEmbedder:
    def embed(self, texts):
        import torch
        vocab = ["pick", "knife", "slice", "tomato", "lamp", "turn"]
        rows = [torch.tensor([float(w in t.lower()) for w in vocab]) + 1e-6 for t in texts]
        return torch.stack([r / r.norm() for r in rows])


def factory(**kwargs):
    def build():
        return Scripted(**kwargs)
    return build


@pytest.fixture(scope="module", autouse=True)
def local_ray():
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
             _node_ip_address="127.0.0.1")
    yield
    ray.shutdown()


def pool(timeout_s=30.0, num_replicas=2, max_consecutive_failures=10, **kwargs):
    config = LLMConfig(num_samples=2, verb_prefix=False)
    return LLMPool(prompts=PROMPTS, config=config, num_replicas=num_replicas, timeout_s=timeout_s,
                   backend_factory=factory(**kwargs), num_cpus_per_replica=0.5,
                   embedder_factory=WordEmbedder,
                   max_consecutive_failures=max_consecutive_failures)


def test_answers_pass_through_the_replicas():
    p = pool()
    answer = p.propose(LIBRARY, ["Pick up the knife."])
    assert max(zip(answer.value, LIBRARY, strict=True))[1] == "Slice the tomato."
    assert p.summarize(["Pick up the knife.", "Turn on the lamp."]).value == "Slice the tomato."
    assert p.score("Slice a tomato.", [], LIBRARY).value == [-1.0] * 3
    assert p.failures == 0
    p.shutdown()


@pytest.mark.slow  # ~20 s
def test_a_failing_model_gives_logged_fallbacks(caplog):
    p = pool(fail=True)
    answer = p.propose(LIBRARY, ["Pick up the knife."])
    assert answer.value == pytest.approx([1 / 3] * 3)
    assert answer.transcript["fallback"] == "uniform"
    assert "server is down" in answer.transcript["error"]
    summary = p.summarize(LIBRARY[:2])
    assert summary.value == "Pick up the knife. Slice the tomato."
    assert summary.transcript["source"] == "fallback"
    assert p.failures == 2 and "using the fallback" in caplog.text
    p.shutdown()


def test_a_slow_model_times_out_into_the_fallback():
    p = pool(timeout_s=1.0, delay_s=5.0)
    started = time.perf_counter()
    answer = p.propose(LIBRARY, ["Pick up the knife."])
    assert time.perf_counter() - started < 4.0
    assert answer.transcript["fallback"] == "uniform" and "Timeout" in answer.transcript["error"]
    p.shutdown()


def test_replica_count_is_validated():
    with pytest.raises(ValueError, match="num_replicas"):
        LLMPool(prompts=PROMPTS, config=LLMConfig(), num_replicas=0)
    with pytest.raises(ValueError, match="max_consecutive_failures"):
        LLMPool(prompts=PROMPTS, config=LLMConfig(), max_consecutive_failures=0)


@pytest.mark.slow  # ~25 s
def test_the_circuit_breaker_opens_after_failures_in_a_row():
    p = pool(fail=True, max_consecutive_failures=3)
    for _ in range(2):
        assert p.propose(LIBRARY, ["Pick up the knife."]).transcript["fallback"] == "uniform"
    with pytest.raises(LLMUnavailable, match="3 calls in a row.*server is down"):
        p.summarize(LIBRARY[:2])
    p.shutdown()
    working = pool(max_consecutive_failures=2)
    working.consecutive_failures = 1  # one failure, then an answer: the count starts again
    working.propose(LIBRARY, ["Pick up the knife."])
    assert working.consecutive_failures == 0
    working.shutdown()


@pytest.mark.slow  # ~20 s
def test_a_replica_killed_during_a_request_restarts_and_the_request_is_answered():
    p = pool(num_replicas=1, delay_s=2.0)
    pid = ray.get(p.replicas[0].pid.remote())
    answers = []
    call = threading.Thread(target=lambda: answers.append(
        p.propose(LIBRARY, ["Pick up the knife."])))
    call.start()
    time.sleep(1.0)  # the request is being answered
    os.kill(pid, signal.SIGKILL)
    call.join(timeout=60)
    (answer,) = answers
    # asked again once the replica was back: a real answer
    assert "error" not in answer.transcript and answer.transcript["model"] == "scripted"
    assert p.failures == 0 and p.retries >= 1
    assert ray.get(p.replicas[0].pid.remote()) != pid
    p.shutdown()


def test_a_replica_dead_for_good_falls_back_then_opens_the_breaker():
    p = pool(num_replicas=1, max_consecutive_failures=2)
    ray.kill(p.replicas[0], no_restart=True)
    answer = p.propose(LIBRARY, ["Pick up the knife."])
    assert answer.transcript["fallback"] == "uniform" and "Died" in answer.transcript["error"]
    with pytest.raises(LLMUnavailable):
        p.propose(LIBRARY, ["Pick up the knife."])


def test_a_replica_serves_the_real_model():
    p = LLMPool(prompts=PROMPTS,
                config=LLMConfig(model="smollm2-135m", num_samples=2), num_replicas=1,
                num_cpus_per_replica=0.5)
    answer = p.propose(LIBRARY, ["Pick up the knife."])
    assert p.failures == 0 and answer.transcript["model"] == "smollm2-135m"
    assert sum(answer.value) == pytest.approx(1.0) and len(answer.transcript["samples"]) == 2
    exact = p.propose(LIBRARY, ["Pick up the knife."], mode="exact")
    assert len(exact.transcript["scores"]) == 3
    p.shutdown()


@pytest.mark.slow  # ~60 s
def test_a_gemma_replica_told_the_skill_texts_samples_from_the_cut_vocabulary(tmp_path):
    """The default bootstrapping path: the driver writes the skill texts into the run
    directory, the replica reads them and builds (or reuses) the cut-vocabulary copy, and its
    proposals and summaries come from it; a replica killed and restarted by Ray reads them
    again (its constructor arguments are a path, not texts held in the object store)."""
    import json

    texts = tmp_path / "llm_skill_texts.json"
    texts.write_text(json.dumps(LIBRARY))
    p = LLMPool(prompts=PROMPTS,
                config=LLMConfig(num_samples=3), num_replicas=1, num_cpus_per_replica=0.5,
                skill_texts_file=texts)
    answer = p.propose(LIBRARY, ["Pick up the knife."])
    summary = p.summarize(["Pick up the knife.", "Put the knife in the drawer."])
    assert p.failures == 0
    vocabulary = answer.transcript["sample_vocabulary"]
    assert 30_000 < vocabulary < 40_000  # of 262,144
    assert summary.transcript["attempts"][0]["sample_vocabulary"] == vocabulary
    os.kill(ray.get(p.replicas[0].pid.remote()), signal.SIGKILL)
    again = p.propose(LIBRARY, ["Put the knife in the drawer."])  # a fresh request
    assert p.failures == 0 and again.transcript["sample_vocabulary"] == vocabulary
    p.shutdown()
