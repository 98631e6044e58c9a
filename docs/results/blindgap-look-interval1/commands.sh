#!/bin/bash
# interleaved base / look (min_interval_s=1) pairs, 2 val_mini episodes of 60 s, nothing accepted
cd "$(git rev-parse --show-toplevel)"
E=data/objectnav/val_mini/val_mini.json.gz
for i in 1 2 3; do
  echo "== base$i $(date +%T) load $(cut -d' ' -f1 /proc/loadavg)"
  .venv/bin/python -m pipeline run profiles/rtnav.yaml --episodes $E --limit 2 --quiet \
    --set stages.sim.params.max_episode_s=60 --set stages.planner.params.policy.verifier.min_score=1.0 \
    --out runs/bg-base$i > runs/bg-base$i.log 2>&1
  echo "   end $(date +%T) load $(cut -d' ' -f1 /proc/loadavg)"
  echo "== look$i $(date +%T) load $(cut -d' ' -f1 /proc/loadavg)"
  .venv/bin/python -m pipeline run profiles/rtnav-look.yaml --episodes $E --limit 2 --quiet \
    --set stages.sim.params.max_episode_s=60 --set stages.planner.params.policy.verifier.accept=1.0 \
    --set stages.looker.params.always=true --set stages.looker.params.min_interval_s=1 \
    --out runs/bg-look$i > runs/bg-look$i.log 2>&1
  echo "   end $(date +%T) load $(cut -d' ' -f1 /proc/loadavg)"
done
