"""Solving gait NLPs: IPOPT set-up and diagnostics, initial guesses, warm-started continuation over speed."""
