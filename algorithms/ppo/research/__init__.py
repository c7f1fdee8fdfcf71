"""PPO's research tooling: commands that made the record of research/ppo/README.md.

Neither the board nor ``mcabench train ppo`` imports this subpackage; it runs the shipped
code on many policies at once to compare training configurations.

- :mod:`.seed_scores`: ``python -m mcabench.algorithms.ppo.research.seed_scores POLICY.npz
  ... --out scores.csv``, the table of every seed's scores (research/ppo/seed-scores/).
"""
