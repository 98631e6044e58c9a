"""The evaluation: many episodes of several agents in `sync` and `real` mode, run as ordinary run
folders, and the comparison they make (the seed paper's Table I, with 95% intervals).

    plan       which runs an eval needs: agents, modes, episodes, the graph hash that names a result
    execute    running them (resuming what a previous eval left), the progress display
    records    reading the per-episode rows back out of finished (or interrupted) run folders
    statistics Wilson and bootstrap intervals, the paired bootstrap
    table      table.json: per agent and mode, per pair of agents
    report     report.md and its figures (plots: the PNGs and the JSON behind each)
    cli        the `eval` and `report` verbs of `python -m pipeline`
"""
