"""Planning: the RTNav decision logic (`policy.py`) and its stage adapter (`stage.py`)."""
