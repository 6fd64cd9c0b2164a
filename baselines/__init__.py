"""Baselines on top of slungload_gym: the reference policy, the benchmark suite, evaluation, SB3 adaptation."""
