"""rerun views of dataset episodes, evaluation rollouts and world-model reconstructions."""
