"""The task coordinates a teleoperator can run, by name, and their dimension m (a module of
its own: the scenario schema needs them without loading any robot)."""

TASKS = {"position": 3, "pose": 6}
