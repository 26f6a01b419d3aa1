"""The application layer: what a user runs (the ``boss`` CLI and its text output) and the
experiments built from the components below it (``boss report``, the main job).

It is the only layer that may import everything: the actors (Ray), the learner, the LLM
service and the core. Nothing below imports it (import-linter contracts in pyproject.toml).
"""
