"""Each scene's prompts are its own: the robot, the setting and the in-context examples come
from the scene (``Scene.prompt_context``), never from another scene's defaults, and no example
is an evaluation task."""

import re

import pytest
from support import ExactMatchEmbedder, ScriptedLLM

from boss.config import LLMConfig, TaskEvalConfig
from boss.envs.scene import PromptContext, get_scene
from llm_service.planner import make_planner
from llm_service.service import LLMService


def _words(texts) -> set[str]:
    return {w for t in texts for w in re.findall(r"[a-z]+", t.lower())}


def _scene_texts(name: str) -> list[str]:
    """Every text a scene's prompts can be built from: its context, library and tasks."""
    scene = get_scene(name)
    context = scene.prompt_context()
    texts = [context.robot, context.setting]
    for e in (*context.examples, *context.summary_examples):
        texts += [e.task, *e.steps]
    for layout in scene.layouts():
        texts += [t for t, _ in scene.initial_library(layout)]
        texts += [t.instruction for t in scene.task_suite(layout).tasks]
        texts += scene.objects(layout)
    return texts


class RecordingLLM(ScriptedLLM):
    """A scripted model that keeps every prompt it was given."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.prompts: list[str] = []

    def sample(self, prompt, max_tokens, temperature, seed=0):
        self.prompts.append(prompt)
        return super().sample(prompt, max_tokens, temperature, seed)

    def score(self, prompt, continuations):
        self.prompts.append(prompt)
        return super().score(prompt, continuations)


def _all_prompts(scene_name: str, context: PromptContext | None = None) -> list[str]:
    """The prompts of every operation a run of ``scene_name`` asks its LLM for."""
    scene = get_scene(scene_name)
    layout = scene.layouts()[0]
    library = [t for t, _ in scene.initial_library(layout)]
    backend = RecordingLLM([(library[1], 0.5)])
    service = LLMService(LLMConfig(num_samples=2), backend=backend,
                         embedder=ExactMatchEmbedder(),
                         prompts=context or scene.prompt_context())
    service.propose(library, library[:1])
    service.summarize(library[:2])
    service.score("do the first task", library[:1], library)
    service.propose_for_instruction("do the first task", [], library)
    service.program("do the first task", library, scene.objects(layout))
    return backend.prompts


@pytest.mark.parametrize("scene,other,sentinel", [("jaco", "household", "household"),
                                                  ("household", "jaco", "drainer")])
def test_a_scenes_prompts_hold_no_word_only_another_scene_uses(scene, other, sentinel):
    # the prompts' own wording, with a context that says nothing
    wording = _words(_all_prompts(scene, PromptContext("", "", (), ())))
    foreign = _words(_scene_texts(other)) - _words(_scene_texts(scene)) - wording
    assert sentinel in foreign  # the check has something to find
    prompts = _all_prompts(scene)
    assert len(prompts) >= 5
    for prompt in prompts:
        leaked = _words([prompt]) & foreign
        assert not leaked, (scene, sorted(leaked)[:10])


def test_the_kitchens_examples_are_kitchen_chains_and_no_evaluation_task():
    from boss.envs.jaco.language import PHRASES
    from boss.envs.jaco.tasks import TASKS, library_text

    context = get_scene("jaco").prompt_context()
    phrasings = {p for options in PHRASES.values() for p in options}
    library = {library_text(s) for t in TASKS for s in t.skills}
    evaluation = {t.instruction for t in TASKS}
    assert len(context.examples) >= 3 and any(len(e.steps) == 4 for e in context.examples)
    for example in (*context.examples, *context.summary_examples):
        assert set(example.steps) <= phrasings  # written by the kitchen's own phrasings
        assert not set(example.steps) & library  # never a library entry verbatim
        assert example.task not in evaluation and example.task not in phrasings
    # a long example is no evaluation task's chain under another name
    chains = {tuple(_kind(s) for s in e.steps) for e in context.examples}
    assert not chains & {tuple(str(s) for s in t.skills) for t in TASKS if t.length > 2}
    # the kitchen's planner prompt carries them (ProgPrompt gets kitchen programs)
    backend = RecordingLLM([("    pick_up_the_black_bowl()\n", 0.9)])
    service = LLMService(LLMConfig(), backend=backend, embedder=ExactMatchEmbedder(),
                         prompts=context)
    planner = make_planner(TaskEvalConfig(floorplan="jaco", planner="progprompt"), LLMConfig(),
                           service)
    planner.program(TASKS[0].instruction)
    assert any("def serve_the_bowl_on_the_plate():" in p for p in backend.prompts)


def _kind(step: str) -> str:
    from boss.envs.jaco.language import PHRASES

    return next(kind for kind, options in PHRASES.items() if step in options)


def test_a_service_without_a_scenes_prompts_is_refused():
    with pytest.raises(TypeError, match="prompts"):
        LLMService(LLMConfig(), backend=ScriptedLLM([("x", 0.5)]), embedder=ExactMatchEmbedder())


@pytest.mark.parametrize("name", ["household", "jaco"])
def test_no_template_of_a_scene_can_write_one_of_its_evaluation_instructions(name):
    from boss.episode import concatenate_annotations

    scene = get_scene(name)
    instructions = [t.instruction for layout in scene.layouts()
                    for t in scene.task_suite(layout).tasks]
    assert instructions
    assert {i: scene.generating_templates(i) for i in instructions
            if scene.generating_templates(i)} == {}
    # the guard recognises what the scene's generators really write
    context = scene.prompt_context()
    for example in (*context.examples, *context.summary_examples):
        assert scene.generating_templates(example.task), example.task
        assert all(scene.generating_templates(step) for step in example.steps), example.steps
    library = [t for t, _ in scene.initial_library(scene.layouts()[0])]
    assert all(scene.generating_templates(text) for text in library)
    assert scene.generating_templates(concatenate_annotations(library[:2]))


def test_the_kitchens_guard_catches_the_papers_wording_of_the_rack_task():
    # the paper's instruction is the put-in-rack primitive's library text, word for word
    scene = get_scene("jaco")
    assert scene.generating_templates("Put the black bowl in the dish rack.") == [
        "put the black bowl in the dish rack"]
    assert scene.generating_templates("put the black bowl in the dish rack, then wait") == []
