"""LLM proposal speed: the paper's procedure against boss's, same model, same run.

* ``paper_procedure_ms_per_call``: N fresh samples per proposal with no caches at all (the KV
  cache is cleared before every sample, and every text is embedded anew);
* ``boss_ms_per_call``: boss with the prompt prefix warm in the KV cache and the embedding
  cache on, no answer cache, the N samples generated one after another;
* ``parallel_ms_per_call``: the same requests with the N samples decoded together, and how
  often both drew the same N texts;
* ``restricted_ms_per_call``: decoded together by the copy of the model with a cut vocabulary
  (what a bootstrapping run uses: the prompts' and the household annotations' tokens plus the
  most frequent pieces), the probability mass the cut loses at the first sampled token, and
  the total-variation distance of its proposals from the full vocabulary's (same seeds), next
  to the distance between two draws of the full model with different seeds;
* ``shared_prefixes``: the copy's samples decoded with shared prefixes (what runs use: samples
  that drew the same tokens so far are fed once) against one token per sample and step, the
  same seeds in alternating order: ms and tokens fed per call, same texts;
* ``boss_ms_per_call_amortized``: boss with its answer cache over a realistic stream of
  requests (first skills recur during bootstrapping: chains drawn Zipf-like from a few);
* ``exact_ms_per_call``: exact mode (every library skill scored), warm prefix;
* agreement of sample and exact mode: top-1 agreement and mean total-variation distance.

40-skill library, Gemma 3 270M, 2 threads. Prints one JSON object.
Usage: python benchmarks/llm_speed.py [--num-samples N]
"""

from __future__ import annotations

import argparse
import json
import resource
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from boss.config import LLMConfig
from boss.envs.household.tasks import suite_floorplan
from boss.envs.scene import get_scene
from boss.models.language import LanguageEmbedder
from llm_service.backends import LlamaCppBackend
from llm_service.matching import SkillMatcher
from llm_service.prompts import proposal_prompt
from llm_service.service import LLMService

PROMPTS = get_scene("household").prompt_context()


def library_of_40() -> list[str]:
    skills = list(suite_floorplan("unseen-2").skill_library)
    for extra in suite_floorplan("unseen-0").skill_library:
        if len(skills) == 40:
            break
        if extra not in skills:
            skills.append(extra)
    return skills


def paper_procedure(backend: LlamaCppBackend, model, library, chain, n, temperature):
    """N samples, each from a cold KV cache, each sample and skill embedded afresh."""
    prompt = proposal_prompt(library, chain, PROMPTS)
    samples = []
    for i in range(n):
        backend.llm.reset()  # forget the KV cache: the prompt is processed again
        samples.append(backend.sample(prompt, 32, temperature, seed=i))
    embedder = LanguageEmbedder(None)
    embedder._model = model  # the loaded sentence model, but an empty embedding cache
    matches = SkillMatcher(embedder).match([s.text for s in samples], library)
    probs = np.zeros(len(library))
    for sample, (index, _) in zip(samples, matches, strict=True):
        probs[index] += sample.mean_token_prob
    return probs / max(probs.sum(), 1e-12)


def skill_texts(dataset: str | None) -> list[str]:
    """The skill texts a bootstrapping run names: floorplan skills (and a dataset's)."""
    texts = [s for fp in ("unseen-0", "unseen-1", "unseen-2", "unseen-3")
             for s in suite_floorplan(fp).skill_library]
    if dataset:
        texts += json.loads((Path(dataset) / "strings.json").read_text())["annotations"]
    return texts


def first_token_mass_kept(backend: LlamaCppBackend, prompt: str) -> float:
    """Probability the full model gives the cut vocabulary's tokens at the first sampled
    token of ``prompt``."""
    tokens = backend.tokenize(prompt)
    context = backend._context(restricted=False)
    logits = context.prompt(tokens, 1).astype(np.float64)
    context.forget_continuations(len(tokens))
    p = np.exp(logits - logits.max())
    return float(p[backend._restricted.kept].sum() / p.sum())


def _tv(p, q) -> float:
    return 0.5 * float(np.abs(np.asarray(p) - np.asarray(q)).sum())


def shared_prefixes(backend: LlamaCppBackend, library, chains, n: int, temperature: float
                    ) -> dict:
    """The cut-vocabulary copy's N samples per request decoded with shared prefixes (samples
    that drew the same tokens so far are fed once) against one token per unfinished sample
    and step (the decoding before), the same seeds, the two in alternating order per request:
    ms per call, tokens fed per call, and how often both drew the same text."""
    ms = {True: [], False: []}
    fed = {True: 0, False: 0}
    same = []
    context = backend._context(restricted=backend._restricted is not None)
    try:
        for k, chain in enumerate(chains):
            prompt = proposal_prompt(library, chain, PROMPTS)
            texts = {}
            for share in ((True, False) if k % 2 else (False, True)):
                backend.share_prefixes = share
                before, t = context.fed_tokens, time.perf_counter()
                texts[share] = [s.text for s in backend.sample_many(prompt, list(range(n)), 32,
                                                                    temperature)]
                ms[share].append((time.perf_counter() - t) * 1000)
                fed[share] += context.fed_tokens - before
            same.append(np.mean([a == b for a, b in zip(texts[True], texts[False],
                                                           strict=True)]))
    finally:
        backend.share_prefixes = True
    return {"ms_per_call": round(float(np.mean(ms[True])), 1),
            "unshared_ms_per_call": round(float(np.mean(ms[False])), 1),
            "speedup": round(float(np.mean(ms[False]) / np.mean(ms[True])), 2),
            "fed_tokens_per_call": round(fed[True] / len(chains), 1),
            "unshared_fed_tokens_per_call": round(fed[False] / len(chains), 1),
            "same_samples_as_unshared": round(float(np.mean(same)), 3)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num-samples", type=int, default=LLMConfig().num_samples)
    parser.add_argument("--paper-calls", type=int, default=2)
    parser.add_argument("--agreement-chains", type=int, default=8)
    parser.add_argument("--threads", type=int, default=LLMConfig().n_threads)
    parser.add_argument("--dataset", default=None,
                        help="a boss dataset whose annotations the cut vocabulary keeps too "
                             "(default: the evaluation floorplans' skills only)")
    args = parser.parse_args()
    started = time.perf_counter()
    library = library_of_40()
    rng = np.random.default_rng(0)
    config = LLMConfig(num_samples=args.num_samples, answer_cache=False,
                       parallel_samples=False, n_threads=args.threads)
    backend = LlamaCppBackend(config.model, n_threads=args.threads)
    embedder = LanguageEmbedder(None)
    service = LLMService(prompts=PROMPTS, config=config, backend=backend, embedder=embedder)
    service.propose(library, [library[0]])  # load the sentence model, warm the prefix

    chains = [[s] for s in library[1:1 + args.agreement_chains]]
    paper_ms = []
    for chain in chains[:args.paper_calls]:
        t = time.perf_counter()
        paper_procedure(backend, embedder._model, library, chain, args.num_samples,
                        config.temperature)
        paper_ms.append((time.perf_counter() - t) * 1000)

    # the same requests with the N samples decoded together (one llama.cpp batch per token)
    parallel = LLMService(prompts=PROMPTS,
                          config=replace(config, parallel_samples=True), backend=backend,
                          embedder=embedder)
    boss_ms, parallel_ms, exact_ms, top1, tv, same = [], [], [], [], [], []
    tv_parallel, tv_seeds = [], []  # the batched path's effect vs plain sampling noise
    batched_values = []
    for chain in chains:
        sampled = service.propose(library, chain, mode="sample")
        batched = parallel.propose(library, chain, mode="sample")  # the same seeds
        batched_values.append(batched.value)
        other_seeds = service.propose(library, chain, mode="sample")  # the next draw's seeds
        tv_parallel.append(_tv(sampled.value, batched.value))
        tv_seeds.append(_tv(sampled.value, other_seeds.value))
        exact = service.propose(library, chain, mode="exact")
        boss_ms.append(sampled.transcript["latency_ms"])
        parallel_ms.append(batched.transcript["latency_ms"])
        same.append(np.mean([a["sample"] == b["sample"] for a, b in zip(
            sampled.transcript["samples"], batched.transcript["samples"], strict=True)]))
        exact_ms.append(exact.transcript["latency_ms"])
        top1.append(int(np.argmax(sampled.value) == np.argmax(exact.value)))
        tv.append(0.5 * float(np.abs(np.array(sampled.value) - np.array(exact.value)).sum()))

    # a bootstrapping-like stream: 60 requests over 12 chains, frequencies ~ 1/rank
    distinct = [[s] for s in library[10:22]]
    weights = 1 / np.arange(1, len(distinct) + 1)
    stream = rng.choice(len(distinct), size=60, p=weights / weights.sum())
    cached = LLMService(prompts=PROMPTS,
                        config=LLMConfig(num_samples=args.num_samples), backend=backend,
                        embedder=embedder)
    t = time.perf_counter()
    for i in stream:
        cached.propose(library, distinct[i])
    amortized_ms = (time.perf_counter() - t) * 1000 / len(stream)

    # the same requests sampled by the cut-vocabulary copy (what bootstrapping runs use);
    # from here on the backend samples from the copy
    restricted = LLMService(prompts=PROMPTS,
                            config=replace(config, parallel_samples=True), backend=backend,
                            embedder=embedder, skill_texts=skill_texts(args.dataset))
    restricted.propose(library, [library[0]])  # its context's prefix, warm like the others'
    restricted_ms, tv_restricted, kept_mass = [], [], []
    for chain, batched in zip(chains, batched_values, strict=True):
        cut = restricted.propose(library, chain, mode="sample")  # the same seeds
        restricted_ms.append(cut.transcript["latency_ms"])
        tv_restricted.append(_tv(batched, cut.value))
        kept_mass.append(first_token_mass_kept(backend, proposal_prompt(library, chain, PROMPTS)))
    respelled = backend.respelled_prompts
    shared = shared_prefixes(backend, library, chains, args.num_samples, config.temperature)

    result = {
        "paper_procedure_ms_per_call": round(float(np.mean(paper_ms)), 1),
        "boss_ms_per_call": round(float(np.mean(boss_ms)), 1),
        "parallel_ms_per_call": round(float(np.mean(parallel_ms)), 1),
        "speedup_parallel_vs_boss": round(float(np.mean(boss_ms) / np.mean(parallel_ms)), 2),
        "parallel_same_samples_as_sequential": round(float(np.mean(same)), 3),
        "tv_parallel_vs_sequential_same_seeds": round(float(np.mean(tv_parallel)), 3),
        "tv_sequential_other_seeds": round(float(np.mean(tv_seeds)), 3),
        "restricted_ms_per_call": round(float(np.mean(restricted_ms)), 1),
        "speedup_restricted_vs_boss": round(float(np.mean(boss_ms) / np.mean(restricted_ms)),
                                            2),
        "restricted_vocabulary": restricted.sample_vocabulary,
        "restricted_respelled_prompts": respelled,
        "restricted_first_token_mass_kept": round(float(np.mean(kept_mass)), 3),
        "tv_restricted_vs_parallel_same_seeds": round(float(np.mean(tv_restricted)), 3),
        "shared_prefixes": shared,
        "boss_ms_per_call_amortized": round(amortized_ms, 1),
        "exact_ms_per_call": round(float(np.mean(exact_ms)), 1),
        "speedup_amortized_vs_paper": round(float(np.mean(paper_ms)) / amortized_ms, 1),
        "speedup_per_call_vs_paper": round(float(np.mean(paper_ms) / np.mean(boss_ms)), 1),
        "top1_agreement_sample_vs_exact": round(float(np.mean(top1)), 3),
        "mean_total_variation_sample_vs_exact": round(float(np.mean(tv)), 3),
        "library_size": len(library), "num_samples": args.num_samples,
        "threads": args.threads,
        "stream": {"requests": len(stream), "distinct_chains": int(len(set(stream.tolist())))},
        "model": config.model, "seconds": round(time.perf_counter() - started, 1),
        # one replica's footprint: the llama context plus the sentence-embedding model
        "peak_rss_mib": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024),
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
