# mix56k-20: the mix56k mixture at 1/20 of its size (2,805 episodes of 20 steps, the same proportions;
# about an hour on 2 cores, minutes on a Ray cluster): a real slice of the paper's data.
name: mix56k-20
version: 3.0.0
physics: v3  # task v3: physics v2 at the paper's framing (docs/environment.md); 1.x: v1, 2.x: task v2 (the close framing)
description: PlaNet-ClothPick's mixture at 1/20 of its size (2,800 train, 5 world-model test).
seed: 0
steps: 20
storage: image
image_keys: [rgb, depth, mask]
shard_episodes: 50
states: dev
test_episodes: 5
groups:
  - episodes: 2505
    start: crumpled
    policies:
      - {policy: random, fraction: 0.1}
      - {policy: corner, fraction: 0.1}
      - {policy: [oracle, "fold-*"], fraction: 0.4}
      - {policy: [noisy-oracle, "noisy-fold-*"], fraction: 0.3}
      - {policy: mix, fraction: 0.1}
  - episodes: 300
    start: flattened
    min_nc: 0.85
    policies:
      - {policy: oracle, fraction: 0.2}
      - {policy: noisy-oracle, fraction: 0.2}
      - {policy: small-drag, fraction: 0.6}
