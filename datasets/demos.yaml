# demos: the oracle's flattening demonstrations alone, for imitation baselines (Transporter); 200 episodes of
# 10 steps from crumpled dev states (the authors' Transporter learned from 2,000).
name: demos
version: 1.0.0
physics: v3  # task v3: physics v2 at the paper's framing (docs/environment.md)
description: The oracle's flattening demonstrations, 200 episodes of 10 steps, for imitation baselines.
seed: 3
steps: 10
storage: image
image_keys: [rgb, depth, mask]
shard_episodes: 25
states: dev
test_episodes: 4
groups:
  - episodes: 200
    start: crumpled
    policies:
      - {policy: oracle, fraction: 1.0}
