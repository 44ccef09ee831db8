# small: about 2,000 episodes with the paper's proportions (about 40 minutes on 2 cores).
name: small
version: 3.0.0
physics: v3  # task v3: physics v2 at the paper's framing (docs/environment.md); 1.x: v1, 2.x: task v2 (the close framing)
description: The paper's data mixture at 2,000 episodes of 20 steps.
seed: 0
steps: 20
storage: image
image_keys: [rgb, depth, mask]
shard_episodes: 25
states: dev
test_episodes: 20
groups:
  - episodes: 1786
    start: crumpled
    policies:
      - {policy: random, fraction: 0.1}
      - {policy: corner, fraction: 0.1}
      - {policy: [oracle, "fold-*"], fraction: 0.4}
      - {policy: [noisy-oracle, "noisy-fold-*"], fraction: 0.3}
      - {policy: mix, fraction: 0.1}
  - episodes: 214
    start: flattened
    min_nc: 0.85
    policies:
      - {policy: oracle, fraction: 0.2}
      - {policy: noisy-oracle, fraction: 0.2}
      - {policy: small-drag, fraction: 0.6}
