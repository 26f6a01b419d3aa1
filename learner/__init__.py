"""The learner half of the actor-learner system: IQL on TorchRL losses, the replay buffer that
mixes offline and online data, checkpoints. Plain PyTorch; Ray appears only in its actor
wrapper. (Filled in by the IQL learner issue.)"""
