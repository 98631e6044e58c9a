#!/bin/bash
# interleaved triples, 2 val_mini episodes of 60 s, nothing accepted: the graph's detector (auto-512)
# alone, with the look at its busiest (min_interval_s=1), and the old auto-320 alone
cd "$(git rev-parse --show-toplevel)"
E=data/objectnav/val_mini/val_mini.json.gz
for i in 1 2 3; do
  echo "== base$i $(date +%T) load $(cut -d' ' -f1 /proc/loadavg)"
  .venv/bin/python -m pipeline run profiles/rtnav.yaml --episodes $E --limit 2 --quiet \
    --set stages.sim.params.max_episode_s=60 --set stages.planner.params.policy.verifier.min_score=1.0 \
    --out runs/bg512-base$i > runs/bg512-base$i.log 2>&1
  echo "== look$i $(date +%T) load $(cut -d' ' -f1 /proc/loadavg)"
  .venv/bin/python -m pipeline run profiles/rtnav-look.yaml --episodes $E --limit 2 --quiet \
    --set stages.sim.params.max_episode_s=60 --set stages.planner.params.policy.verifier.accept=1.0 \
    --set stages.looker.params.always=true --set stages.looker.params.min_interval_s=1 \
    --out runs/bg512-look$i > runs/bg512-look$i.log 2>&1
  echo "== base320-$i $(date +%T) load $(cut -d' ' -f1 /proc/loadavg)"
  .venv/bin/python -m pipeline run profiles/rtnav.yaml --episodes $E --limit 2 --quiet \
    --set stages.sim.params.max_episode_s=60 --set stages.planner.params.policy.verifier.min_score=1.0 \
    --set stages.detector.params.backend.runner=auto-320 \
    --out runs/bg512-base320-$i > runs/bg512-base320-$i.log 2>&1
  echo "   end $(date +%T) load $(cut -d' ' -f1 /proc/loadavg)"
done
