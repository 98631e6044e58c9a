"""The observation's category encoding: what the `category` mask's values mean. The simulator
writes it and the agent reads it (the semantic detector, the planner's vocabulary), so it lives
here, not in the simulator: the agent's processes never import the mesh stack for 12 names."""

from __future__ import annotations

CATEGORIES = ("chair", "couch", "bed", "toilet", "tv", "plant", "table", "cabinet", "sink", "refrigerator",
              "bathtub", "lamp")
CATEGORY_ID = {c: i + 1 for i, c in enumerate(CATEGORIES)}  # 0: structure / nothing
