import os
import sys
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("MUJOCO_GL", "egl")  # off-screen rendering; read when mujoco is imported
sys.path.insert(0, str(Path(__file__).parent))  # the shared helpers next to the tests
