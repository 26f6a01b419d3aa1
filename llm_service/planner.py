"""A SayCan-family or ProgPrompt planner (``boss.planners``) on this process's LLM service.

Zero-shot evaluation runs in one process, so the planner talks to an in-process
:class:`~llm_service.service.LLMService` (no Ray); its library is the floorplan's primitive
skills, as in the paper.
"""

from __future__ import annotations

import json
from dataclasses import asdict

from boss.config import SERVER_SCORES_UNTRUSTED, LLMConfig, TaskEvalConfig
from boss.envs.scene import scene_of
from boss.library import SkillLibrary
from boss.planners import (
    PlanCache,
    ProgramPlanner,
    SkillPlanner,
    llm_distribution,
    program_writer,
)
from llm_service.backends import prompt_hash
from llm_service.prompts import progprompt_prompt, saycan_prompt

# the planners' service names no skill texts, so its samples never use the cut vocabulary
LLM_SETTINGS_NOT_SHAPING = ("n_threads", "answer_cache", "proposal_pool", "parallel_samples",
                            "sample_vocab_frequent")


def make_planner(config: TaskEvalConfig, llm: LLMConfig, service=None
                 ) -> SkillPlanner | ProgramPlanner | None:
    """The planner ``config.planner`` names (None for ``none``). ``service`` defaults to an
    ``LLMService`` built from ``llm``."""
    if config.planner == "none":
        return None
    if config.planner == "saycan" and llm.server_url:
        raise ValueError(SERVER_SCORES_UNTRUSTED.format(what="SayCan"))
    prompts = scene_of(config.floorplan).prompt_context()
    if service is None:
        from llm_service.service import LLMService

        service = LLMService(llm, prompts=prompts)
    library = SkillLibrary.initial(config.floorplan).texts
    # everything that shapes p_LLM (settings, the prompt's text), so that a cache file never
    # answers for another setting or an edited prompt
    shaping = {k: v for k, v in asdict(llm).items() if k not in LLM_SETTINGS_NOT_SHAPING}
    if config.planner == "progprompt":
        objects = scene_of(config.floorplan).objects(config.floorplan)
        shaping["prompt"] = prompt_hash(progprompt_prompt("", library, objects, prompts))
        tag = json.dumps(shaping, sort_keys=True, default=str)
        return ProgramPlanner(library, program_writer(service, library, objects),
                              PlanCache(config.plan_cache), cache_tag=tag)
    if config.planner == "saycan":
        shaping["saycan_score"] = config.saycan_score
    shaping["prompt"] = prompt_hash(saycan_prompt("", [], library, prompts))
    tag = json.dumps(shaping, sort_keys=True, default=str)
    return SkillPlanner(config.planner, library,
                        llm_distribution(service, config.planner, library, config.saycan_score),
                        PlanCache(config.plan_cache), cache_tag=tag)
