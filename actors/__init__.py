"""Rollout workers: Ray actors that own several environment instances and a policy copy, run
batched inference across them and stream trajectories to the learner. (Filled in by the
bootstrapping issue.)"""
