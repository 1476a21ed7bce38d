"""Baselines flown on the same throws as the paper's stack, with the same interface."""
