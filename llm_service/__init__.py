"""The LLM proposal service: next-skill proposals, composite-skill summaries and scores, behind
a Ray actor. (Filled in by the LLM service issue.)"""
