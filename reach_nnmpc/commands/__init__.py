"""reach_nnmpc."""
