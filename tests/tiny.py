"""The tiny sizes the tests train at, defined once (conftest.py's shared policies use them)."""

TINY_NETWORK = dict(hidden=32, channels=8, language_hidden=8)
# updates of the shared tiny household policy (conftest.py's household_checkpoint)
HOUSEHOLD_PRETRAIN_UPDATES = 20
# the same as `boss pretrain` flags
TINY_NETWORK_FLAGS = [flag for key, value in TINY_NETWORK.items()
                      for flag in (f"--{key.replace('_', '-')}", str(value))]
