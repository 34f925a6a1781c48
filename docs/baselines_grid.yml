# Baselines table (docs/baselines.md), produced by:
#   sb3-multisoc grid docs/baselines_grid.yml --out docs/baselines.md --n-workers 2
# The paper's test protocol: 1000 episodes of at most 150 steps, seed 1000, ORCA humans, deterministic actions.
episodes: 1000
seed: 1000
max_steps: 150
models:
  straight-to-goal: goal
  ORCA robot: orca
  social-force robot: sf
  MultiSoc (shipped demo model): sb3_multisoc/pretrained/demo.zip
conditions:
  R1H20: {robots: 1, humans: 20}
  R5H20: {robots: 5, humans: 20}
  R6H6: {robots: 6, humans: 6}
  R3H0: {robots: 3, humans: 0}
