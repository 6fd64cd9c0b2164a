"""Training scripts (Stable-Baselines3) for the slungload_gym benchmark suite: ``slungload train``."""
