import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering before anything imports mujoco
