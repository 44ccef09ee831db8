# mix56k: the paper's full mixture, 56,100 episodes of 20 steps (about 40 core-hours: use Ray).
name: mix56k
version: 3.0.0
physics: v3  # task v3: physics v2 at the paper's framing (docs/environment.md); 1.x: v1, 2.x: task v2 (the close framing)
description: PlaNet-ClothPick's 56,100-episode mixture (56,000 train, 100 world-model test).
seed: 0
steps: 20
storage: image
image_keys: [rgb, depth, mask]
shard_episodes: 50
states: dev
test_episodes: 100
groups:
  - episodes: 50100
    start: crumpled
    policies:
      - {policy: random, fraction: 0.1}
      - {policy: corner, fraction: 0.1}
      - {policy: [oracle, "fold-*"], fraction: 0.4}
      - {policy: [noisy-oracle, "noisy-fold-*"], fraction: 0.3}
      - {policy: mix, fraction: 0.1}
  - episodes: 6000
    start: flattened
    min_nc: 0.85
    policies:
      - {policy: oracle, fraction: 0.2}
      - {policy: noisy-oracle, fraction: 0.2}
      - {policy: small-drag, fraction: 0.6}
