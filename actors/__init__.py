"""Rollout workers (Ray actors that own several households and a policy copy, run batched
inference across them and stream episodes to the learner), the `boss bootstrap` driver and the
main job."""
