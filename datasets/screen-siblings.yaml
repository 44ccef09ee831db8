# screen-siblings: 320 sibling groups of 8 candidate actions (2,560 one-step outcomes), the ranking data of a
# screen (with `screen`); the same mixture and roots as `siblings`, another seed.
name: screen-siblings
version: 3.0.0
physics: v3  # task v3: physics v2 at the paper's framing (docs/environment.md); 1.x: v1, 2.x: task v2 (the close framing)
description: Sibling groups for ranking, 8 candidate pick-and-place actions simulated from each of 320 root states, for screens.
seed: 8
steps: 20
storage: image
image_keys: [rgb, depth, mask]
shard_episodes: 50
states: dev
test_episodes: 8
siblings: {candidates: 8, lead_steps: 6, noisy: 2, noise: 0.1}
groups:
  - episodes: 288
    start: crumpled
    policies:
      - {policy: random, fraction: 0.1}
      - {policy: corner, fraction: 0.1}
      - {policy: [oracle, "fold-*"], fraction: 0.4}
      - {policy: [noisy-oracle, "noisy-fold-*"], fraction: 0.3}
      - {policy: mix, fraction: 0.1}
  - episodes: 32
    start: flattened
    min_nc: 0.85
    policies:
      - {policy: oracle, fraction: 0.2}
      - {policy: noisy-oracle, fraction: 0.2}
      - {policy: small-drag, fraction: 0.6}
