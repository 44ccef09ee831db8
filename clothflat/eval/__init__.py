"""Evaluation by tier: rollouts from the eval bank, NC/NI tables, reports and plots."""
