# siblings: 1,152 sibling groups of 8 candidate actions (9,216 one-step outcomes) from root states that the
# paper's policy mixture reaches in 0-6 steps; for learning to rank actions (at v2, 2 cores: see docs/data.md).
# 1.0.0 had 1,600 groups at v1 (20 minutes); 2.0.0 had 1,280 at v2 (31 minutes, 62 with small-half: over the
# 60 minutes of generation that a run's data may cost); 2.1.0 cuts to 1,152 to fit inside them.
name: siblings
version: 3.0.0
physics: v3  # task v3: physics v2 at the paper's framing (docs/environment.md); 1.x: v1, 2.x: task v2 (the close framing)
description: Sibling groups for ranking, 8 candidate pick-and-place actions simulated from each of 1,152 root states.
seed: 7
steps: 20
storage: image
image_keys: [rgb, depth, mask]
shard_episodes: 50
states: dev
test_episodes: 16
siblings: {candidates: 8, lead_steps: 6, noisy: 2, noise: 0.1}
groups:
  - episodes: 1040
    start: crumpled
    policies:
      - {policy: random, fraction: 0.1}
      - {policy: corner, fraction: 0.1}
      - {policy: [oracle, "fold-*"], fraction: 0.4}
      - {policy: [noisy-oracle, "noisy-fold-*"], fraction: 0.3}
      - {policy: mix, fraction: 0.1}
  - episodes: 112
    start: flattened
    min_nc: 0.85
    policies:
      - {policy: oracle, fraction: 0.2}
      - {policy: noisy-oracle, fraction: 0.2}
      - {policy: small-drag, fraction: 0.6}
