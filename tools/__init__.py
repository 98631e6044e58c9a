"""Offline tools, never imported by a running stage. Run from the repository root,
`python -m tools.NAME --help`:

- `generate_episodes`: the episode sets (the install step runs it);
- `calibrate`: the planner's acceptance threshold from runs of the agent;
- `vlm_probe`: p_yes of a VLM backend on verify questions with known answers;
- `reference_check`: the torch CenterNet runner against the stored TF.js fixtures;
- `shadow_policy`: the planner's decisions against another commit's on the same views;
- `keep_results`: a figure's evidence (output, run files, provenance) under `docs/results/`;
- `tfjs_reference/`: regenerates the TF.js fixtures (Node).
"""
