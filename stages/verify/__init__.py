"""The visual verifier on CPU: the detector's second, closer look at a candidate (`look.py`, the
STAND-IN for the VLM looking at the crop), its stage (`stage.py`) and its channel (`messages.py`)."""
