"""The learner half of the actor-learner system: IQL on TorchRL losses, the replay buffer that
mixes offline and online data, checkpoints, pretraining and the online learner of
bootstrapping. Plain PyTorch: `actors/launch.py` runs the online learner as a Ray actor."""
