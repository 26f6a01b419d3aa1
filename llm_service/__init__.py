"""The LLM proposal service: next-skill proposals, composite-skill summaries and SayCan scores
(``service``), over llama.cpp or an OpenAI-compatible server (``backends``), with prompts built
from training-floorplan episodes (``prompts``), verb-prefixed skill matching (``matching``) and
Ray actors with fallbacks (``actor``). Only ``actor`` imports Ray."""
