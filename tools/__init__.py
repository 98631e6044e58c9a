"""Offline tools, never imported by a running stage: episode generation (`generate_episodes`), the
acceptance threshold's calibration (`calibrate`), the planner's behaviour against another commit
(`shadow_policy`); `tfjs_reference/` regenerates the TF.js fixtures (Node). Run from the repository
root: `python -m tools.NAME --help`."""
